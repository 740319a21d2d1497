"""CI's reading of the README and check of the main job's outputs (standard library only; run by ``.ci/run``).

``python3 .ci/quickstart.py commands README.md``
    The two commands of the README's "Quick start" section, exactly as written: the body of each of its two
    ```` ```bash ```` blocks, NUL-separated on stdout, the main job (``fovmpc repro``) first, the test command
    (``python -m pytest``) second. Anything else (no such section, another number of blocks, an unclosed
    fence, a block without its command) exits 1 saying what is wrong: an edit that breaks the format fails
    CI instead of running something else.

``python3 .ci/quickstart.py check-repro DIR``
    The main job's outputs in ``DIR``: every figure is a PNG, ``summary.json`` parses and holds every run
    (RotorPy included: the README's install line brings it), and every claim of ``report.md``'s table has
    a verdict. Exits 1 listing every problem.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

SECTION = "Quick start"
#: What each of the two blocks must run, in this order.
JOBS = (("main job", "fovmpc repro"), ("test command", "python -m pytest"))

#: The figures of ``fovmpc repro`` on its defaults (the README lists them).
FIGURES = (
    "fig2_restart.png", "fig3_path.png", "fig3_barrier.png", "fig4_push.png", "fig5_noisy.png",
    "rotorpy_push.png", "rotorpy_noisy.png", "rotorpy_gusts.png", "fig6_moving_robot.png", "fig7_envelope.png",
    "fig5_vision.png", "fig8_detection_map.png", "team_swarm_three.png", "team_swarm_swap.png",
)
#: ``summary.json`` blocks of the defaults.
SUMMARY_KEYS = (
    "montecarlo", "sweep", "simulation", "push", "noisy", "rotorpy_push", "rotorpy_noisy", "rotorpy_gusts",
    "barriers", "moving_robot", "vision", "team", "solver", "timings_s",
)
#: A verdict cell of ``report.md``'s claims table (``fovmpc.paper.report``): a bare "n/a" is no verdict.
VERDICT = re.compile(r"^(\*\*reproduces\*\*|\*\*does not reproduce\*\*|\*\*cannot tell .+\*\*.*|n/a \(.+\))$")
#: Claims 1–7 (the paper), 8–10 (RotorPy) and 11–12 (the camera in the loop).
MIN_CLAIMS = 12
PNG = b"\x89PNG\r\n\x1a\n"


class FormatError(Exception):
    """The README's quick start is not in the form CI reads."""


def quickstart_commands(readme: str) -> list[str]:
    """The bodies of the two ```` ```bash ```` blocks of the "Quick start" section, in order.

    Raises
    ------
    FormatError
        Naming what is missing or extra.
    """
    lines = readme.splitlines()
    heads = [i for i, line in enumerate(lines) if line.rstrip() == f"## {SECTION}"]
    if len(heads) != 1:
        raise FormatError(f"README.md needs exactly one '## {SECTION}' heading, found {len(heads)}")
    start = heads[0] + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    blocks: list[str] = []
    i = start
    while i < end:
        fence = lines[i].strip()
        if fence.startswith("```"):
            lang = fence[3:].strip()
            close = next((j for j in range(i + 1, end) if lines[j].strip() == "```"), None)
            if close is None:
                raise FormatError(f"README.md line {i + 1}: the ```{lang} block of '{SECTION}' is not closed")
            if lang == "bash":
                body = "\n".join(lines[i + 1:close]).strip()
                if not body:
                    raise FormatError(f"README.md line {i + 1}: an empty ```bash block in '{SECTION}'")
                blocks.append(body)
            i = close + 1
            continue
        i += 1
    if len(blocks) != len(JOBS):
        raise FormatError(f"README.md '{SECTION}' needs exactly {len(JOBS)} ```bash blocks (the main job, then the "
                          f"test command), found {len(blocks)}")
    for body, (what, needle) in zip(blocks, JOBS, strict=True):
        if needle not in body:
            raise FormatError(f"README.md '{SECTION}': the {what}'s block does not run {needle!r}: {body!r}")
    return blocks


def check_repro(out: Path) -> list[str]:
    """Every problem with the main job's outputs in ``out`` (empty: all there)."""
    problems: list[str] = []
    for name in FIGURES:
        p = out / name
        if not p.is_file():
            problems.append(f"{p}: missing")
        elif p.read_bytes()[:8] != PNG:
            problems.append(f"{p}: not a PNG")
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        problems.append(f"{out / 'summary.json'}: {exc}")
    else:
        problems += [f"summary.json: no {key!r}" for key in SUMMARY_KEYS if key not in summary]
        problems += [f"summary.json note: {note}" for note in summary.get("notes", [])]
    try:
        report = (out / "report.md").read_text()
    except OSError as exc:
        return problems + [f"{out / 'report.md'}: {exc}"]
    problems += check_claims(report)
    return problems


def check_claims(report: str) -> list[str]:
    """Every claim of the "## Claims" table of ``report.md`` without a verdict, or a table that is not there."""
    lines = report.splitlines()
    try:
        head = lines.index("## Claims")
    except ValueError:
        return ["report.md: no '## Claims' section"]
    rows = []
    for line in lines[head + 1:]:
        if line.startswith("## "):
            break
        if line.startswith("| ") and not line.startswith(("| # ", "|---")):
            rows.append([c.strip() for c in line.strip().strip("|").split(" | ")])
    problems = []
    if len(rows) < MIN_CLAIMS:
        problems.append(f"report.md: {len(rows)} claims, expected at least {MIN_CLAIMS}")
    for n, row in enumerate(rows, start=1):
        if row[0] != str(n):
            problems.append(f"report.md: claim row {n} is numbered {row[0]!r}")
        if len(row) < 4 or not VERDICT.match(row[-1]):
            problems.append(f"report.md: claim {row[0]} has no verdict: {row[-1]!r}")
    return problems


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "commands":
        try:
            blocks = quickstart_commands(Path(argv[1]).read_text())
        except (OSError, FormatError) as exc:
            print(f"quickstart: {exc}", file=sys.stderr)
            return 1
        sys.stdout.write("\0".join(blocks) + "\0")
        return 0
    if len(argv) == 2 and argv[0] == "check-repro":
        problems = check_repro(Path(argv[1]))
        for p in problems:
            print(f"check-repro: {p}", file=sys.stderr)
        if not problems:
            print(f"check-repro: {argv[1]}: {len(FIGURES)} figures, summary.json and every claim's verdict present")
        return 1 if problems else 0
    print("usage: quickstart.py commands README.md | check-repro DIR", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

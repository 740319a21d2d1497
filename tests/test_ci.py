"""``.ci/quickstart.py``: CI reads the README's quick start as written, refuses a README it cannot read,
and judges a reproduction's ``report.md`` by its verdicts."""

from __future__ import annotations

import importlib.util
import re
import shlex
import sys
import tomllib
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _quickstart() -> ModuleType:
    spec = importlib.util.spec_from_file_location("ci_quickstart", ROOT / ".ci" / "quickstart.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


qs = _quickstart()
README = (ROOT / "README.md").read_text()


def _extras_of(command: str) -> set[str]:
    """The extras a ``pip install ".[a,b]"`` in ``command`` names, self-references of pyproject resolved."""
    raw = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    words = shlex.split(command.replace("&&", " ; "))
    named: set[str] = set()
    for w in words:
        m = re.fullmatch(r"\.\[([^\]]+)\]", w)
        if m:
            named |= {x.strip() for x in m.group(1).split(",")}
    dists: set[str] = set()
    todo = list(named)
    while todo:
        extra = todo.pop()
        for req in raw[extra]:
            m = re.match(r"fovmpc\[([^\]]+)\]", req)
            if m:
                todo += [x.strip() for x in m.group(1).split(",")]
            else:
                dists.add(re.match(r"[A-Za-z0-9._-]+", req).group(0).lower())  # type: ignore[union-attr]
    return dists


def test_the_readme_has_the_two_commands_ci_runs() -> None:
    main, tests = qs.quickstart_commands(README)
    assert "fovmpc repro" in main and main.startswith("python3 -m venv .venv")
    assert "python -m pytest" in tests and tests.startswith("python3 -m venv .venv")


def test_the_main_jobs_install_line_brings_what_repro_imports() -> None:
    """``fovmpc repro`` on its defaults imports RotorPy (its RotorPy runs) and pyarrow (the envelope's rows)."""
    main, _ = qs.quickstart_commands(README)
    assert {"rotorpy", "pyarrow"} <= _extras_of(main), main


GOOD = """# x

## Quick start

```bash
python3 -m venv .venv && fovmpc repro
```

```bash
python -m pytest
```

## Next
"""


@pytest.mark.parametrize(
    ("broken", "says"),
    [
        (GOOD.replace("## Quick start", "## Quickstart"), "exactly one '## Quick start'"),
        (GOOD.replace("## Next", "```bash\nls\n```\n## Next"), "found 3"),
        (GOOD.replace("```bash\npython -m pytest\n```", "```\npython -m pytest\n```"), "found 1"),
        (GOOD.replace("python -m pytest\n```", "python -m pytest\n"), "not closed"),
        (GOOD.replace("fovmpc repro", "FOVMPC").replace("python -m pytest", "fovmpc repro"), "does not run"),
        (GOOD.replace("python -m pytest", ""), "empty"),
    ],
)
def test_a_readme_ci_cannot_read_fails_loudly(broken: str, says: str) -> None:
    assert qs.quickstart_commands(GOOD) == ["python3 -m venv .venv && fovmpc repro", "python -m pytest"]
    with pytest.raises(qs.FormatError, match=re.escape(says)):
        qs.quickstart_commands(broken)


def _report(verdicts: list[str]) -> str:
    rows = "\n".join(f"| {i} | claim | numbers | {v} |" for i, v in enumerate(verdicts, start=1))
    return f"# r\n\n## Claims\n\n| # | claim (paper) | measured here | verdict |\n|---|---|---|---|\n{rows}\n\n## Next\n"


def test_every_claim_needs_a_verdict() -> None:
    ok = ["**reproduces**", "**does not reproduce**", "n/a (no chain without restart)",
          "**cannot tell the arms apart at 4 runs** (95 % intervals overlap)"] + ["**reproduces**"] * 8
    assert qs.check_claims(_report(ok)) == []
    bare = ok[:2] + ["n/a"] + ok[3:]
    assert qs.check_claims(_report(bare)) == ["report.md: claim 3 has no verdict: 'n/a'"]
    assert qs.check_claims(_report(ok[:11])) == ["report.md: 11 claims, expected at least 12"]
    assert qs.check_claims("# r\n") == ["report.md: no '## Claims' section"]

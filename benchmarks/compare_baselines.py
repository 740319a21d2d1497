"""Issue 12's comparisons, rerunnable: the barrier MPC against RotorPy's SE3 controller clipped to the
same input box, and the paper's barrier against the recentred one.

    python benchmarks/compare_baselines.py [--out FILE] [--only laws|barriers] [--plant rotorpy|linear]

Prints one JSON document (and writes it to ``--out``): for ``rotorpy_gusts`` and ``rotorpy_push_zmin``
the position RMS away from pushes of both controllers and their ratio (target ≤ 1.3); for the Sec. IV
simulation stretched to 600 s and the Fig. 4 push, both barriers' hover offset, integral growth, RMS
and climb after the release. Every arm runs the same scenario file with the same seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fovmpc.paper.compare import compare_barriers, compare_laws
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--only", choices=("laws", "barriers"), default=None)
    ap.add_argument("--plant", choices=("rotorpy", "linear"), default="rotorpy", help="plant of the SE3 comparison")
    args = ap.parse_args()
    result: dict[str, object] = {}
    if args.only in (None, "laws"):
        for name in ("rotorpy_gusts", "rotorpy_push_zmin"):
            sc = load_scenario(SCENARIO_DIR / f"{name}.toml", {"plant": args.plant})
            result[f"laws/{name}"] = compare_laws(sc)
            print(json.dumps({name: result[f"laws/{name}"]}), flush=True)
    if args.only in (None, "barriers"):
        runs = {
            "fig3_simulation_600s": load_scenario(SCENARIO_DIR / "fig3_simulation.toml", {"duration": 600.0}),
            "fig4_push": load_scenario(SCENARIO_DIR / "fig4_push.toml"),
        }
        for key, sc in runs.items():
            result[f"barriers/{key}"] = compare_barriers(sc)
            print(json.dumps({key: result[f"barriers/{key}"]}), flush=True)
    text = json.dumps(result, indent=2)
    if args.out is not None:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()

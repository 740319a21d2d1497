"""Whether this machine can run the RotorPy simulator node in real time (a precondition of the hil tests that
need the simulator to keep pace, like Java is one of every hil test)."""

from __future__ import annotations

import functools
from pathlib import Path
import statistics
import time

import pytest

#: The simulator's share of its 10 ms period that one plant step may take (the rest: sensing, publishing).
SHARE = 0.5


@functools.lru_cache(maxsize=1)
def plant_step_ms() -> tuple[float, float]:
    """Median wall time of one 10 ms RotorPy step of the hil world (ms), and the period (ms)."""
    from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario
    from fovmpc.vehicle.base import GRAVITY, AttitudeCommand

    sc = load_scenario(SCENARIO_DIR / "hil.toml")
    world = sc.build_world(realtime=True)
    period = 1.0 / sc.world.realtime.rate_hz
    hover = AttitudeCommand(0.0, 0.0, 0.0, GRAVITY)
    for _ in range(5):
        world.plant.step(hover, period)
    times = []
    for _ in range(30):
        t0 = time.perf_counter()
        world.plant.step(hover, period)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3, period * 1e3


#: The share for the moving-robot hil run: measured on the project's 2-core machine with one plant step at
#: 3.7–5 ms (0.37–0.5 of the period), the static hil runs met their bounds but the moving robot's missed its
#: latency bound (p99 46 ms against 20 ms): its run needs more room than the static one.
ROBOT_SHARE = 0.3


def require_real_time(share: float = SHARE) -> None:
    """Skip (with the measured numbers) when one plant step takes more than ``share`` of the period."""
    step, period = plant_step_ms()
    if step > share * period:
        pytest.skip(f"one RotorPy step of the simulator node takes {step:.1f} ms of its {period:.0f} ms period on "
                    f"this machine: it cannot run in real time here")


#: The largest fraction of its releases the simulator node may miss in a run whose latency a test judges.
MISSED_RELEASES = 0.05


def require_kept_pace(realtime: dict, limit: float = MISSED_RELEASES) -> None:
    """Skip (with the run's numbers) when the simulator node of a finished hil run missed more than ``limit``
    of its releases: the machine did not run the simulator in real time during that run (another load came
    after :func:`require_real_time`'s measurement), so its fixes were late and the run cannot judge the
    controller's latency. ``realtime`` is the ``realtime`` block of the run's summary."""
    steps, missed = int(realtime["sim_steps"]), int(realtime["sim_deadline_misses"])
    if steps and missed > limit * steps:
        pytest.skip(f"the simulator node missed {missed} of its {steps} releases in this run (more than "
                    f"{limit:.0%}): the machine did not keep it in real time")


def linear_scenario(directory: Path, pushes: bool = True) -> Path:
    """``scenarios/hil_linear.toml`` (the linear plant: it keeps pace on a loaded machine), written to
    ``directory`` without its hand push when ``pushes`` is False."""
    from fovmpc.runs.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "hil_linear.toml").read_text()
    if not pushes:
        text = text.split("\n[[pushes]]", 1)[0] + "\n"
    path = directory / ("hil_linear.toml" if pushes else "hil_linear_still.toml")
    path.write_text(text)
    return path

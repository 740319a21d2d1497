"""The paper's reproduction, built on the library (:mod:`fovmpc.runs`): every run of ``fovmpc repro``
(:mod:`~fovmpc.paper.repro`), its ``report.md`` (:mod:`~fovmpc.paper.report`), the side-by-side
comparisons of barriers and control laws (:mod:`~fovmpc.paper.compare`) and the moving-robot section
(:mod:`~fovmpc.paper.moving_robot`, Figs. 6–7).

Nothing in the library imports this package; only :mod:`fovmpc.cli` does. The names below are imported on
first use, so that importing one module of the package does not load the others.
"""

from ..lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "reproduce": ".repro",
        "write_report": ".report",
        "compare_barriers": ".compare",
        "compare_laws": ".compare",
        "run_metrics": ".compare",
        "moving_robot_section": ".moving_robot",
    },
)

__all__ = ["compare_barriers", "compare_laws", "moving_robot_section", "reproduce", "run_metrics", "write_report"]

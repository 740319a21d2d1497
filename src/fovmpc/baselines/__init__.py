"""Controllers a RotorPy user would otherwise pick, flown on the same plant, sensors and scenarios.

:class:`~fovmpc.baselines.se3.ClippedSE3` is selected with ``ControllerConfig(law="se3")`` (or
``[controller] law = "se3"`` in a scenario file); :mod:`fovmpc.paper.compare` runs the comparisons.
"""

from .se3 import ClippedSE3

__all__ = ["ClippedSE3"]

"""Plain script entry of the benchmark: ``python benchmarks/run_bench.py [--out DIR] [--steps N] [--quick]``.

The same as ``fovmpc bench`` (see :mod:`fovmpc.bench`); kept here so the benchmark runs from a checkout
without the console script.
"""

from __future__ import annotations

import sys

from fovmpc.bench import main

if __name__ == "__main__":  # the Monte Carlo section spawns processes that re-import this file
    sys.exit(main())

"""Runs: scenario files, the closed loop, the run record, Monte Carlo studies and sweeps (the paper's
reproduction built on them is :mod:`fovmpc.paper`)."""

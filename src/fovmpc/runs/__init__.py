"""Runs: scenario files, the closed loop, the run record, Monte Carlo studies, the paper's reproduction."""

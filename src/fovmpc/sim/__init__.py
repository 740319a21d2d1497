"""Closed-loop simulation: scenarios, runs, Monte Carlo."""

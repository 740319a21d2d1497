"""Monte Carlo: same seeds per arm, same numbers whatever the job count, chains detected."""

import numpy as np

from fovmpc.runs.montecarlo import ends_in_chain, run_montecarlo, run_seed
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def test_chain_definition():
    assert ends_in_chain(np.array([0, 0, 2, 2, 2]), 3)
    assert not ends_in_chain(np.array([2, 2, 2, 0, 2]), 3)
    assert not ends_in_chain(np.array([2, 2]), 3)


def test_same_numbers_for_one_and_two_jobs():
    sc = load_scenario(SCENARIO_DIR / "fig2_montecarlo.toml", {"duration": 5.0})
    a = run_montecarlo(sc, 6, jobs=1)
    b = run_montecarlo(sc, 6, jobs=2)
    for arm in a:
        for (sa, _), (sb, _) in zip(a[arm], b[arm]):
            assert (sa.run, sa.seed, sa.failed_solves, sa.violation_steps, sa.chain) == (
                sb.run, sb.seed, sb.failed_solves, sb.violation_steps, sb.chain)
    # every arm sees the same seeds
    seeds = {arm: [s.seed for s, _ in lst] for arm, lst in a.items()}
    assert len({tuple(v) for v in seeds.values()}) == 1
    assert seeds["paper_restart"] == [run_seed(sc.seed, i) for i in range(6)]

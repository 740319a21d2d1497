"""Separating half-spaces between vehicles (``fovmpc.separation``): the separation they guarantee, reach,
the deadlock rule and the recovery, the argument checks, and two vehicles that swap places through the
solver's extra rows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.model import POS
from fovmpc.separation import RECOVERY_SLACK, separating_rows

N = 10


def _project_inside(x: np.ndarray, n: np.ndarray, c: float, margin: float = 0.0) -> np.ndarray:
    """``x`` moved along ``n`` (unit) onto ``n·x ≤ c − margin`` if it is outside."""
    v = n @ x - (c - margin)
    return x - max(v, 0.0) * n


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), d_min=st.floats(0.1, 2.0), sa=st.floats(0.0, 0.5), sb=st.floats(0.0, 0.5),
       angle=st.floats(0.0, math.pi / 4), mode=st.sampled_from(["plan", "voronoi"]), spread=st.floats(0.05, 4.0))
def test_both_sides_kept_means_d_min_apart(seed, d_min, sa, sb, angle, mode, spread) -> None:
    """A builds its rows from (its plan, B's), B from (its plan, A's): any two points on their sides of stage
    i's rows are at least β_A,i + β_B,i apart (d_min + σ_A + σ_B when neither is recovering)."""
    rng = np.random.default_rng(seed)
    pa = rng.normal(0.0, spread, (N, 3)) + np.array([0.0, 0.0, 17.0])
    pb = rng.normal(0.0, spread, (N, 3)) + np.array([0.0, 0.0, 17.0])
    ref_a, ref_b = rng.normal(0.0, 1.0, (N, 3)), rng.normal(0.0, 1.0, 3)
    ra = separating_rows(pa, pb[None], d_min, sa, reach=100.0, reference=ref_a, mode=mode, deadlock_angle=angle,
                         own_id=3, neighbour_ids=[7])
    rb = separating_rows(pb, pa[None], d_min, [sb], reach=100.0, reference=ref_b, mode=mode, deadlock_angle=angle,
                         own_id=7, neighbour_ids=[3])
    assert ra.rows.shape == (N, 1, 3) and rb.b.shape == (N, 1)
    assert ra.recovering[0] == rb.recovering[0] or sa != sb  # the same pair, the same buffers: the same ramp
    np.testing.assert_allclose(np.linalg.norm(ra.rows, axis=2), 1.0, rtol=1e-12)
    np.testing.assert_allclose(ra.rows, -rb.rows, atol=1e-12)  # opposite normals: the planes coincide
    for i in range(N):
        na, nb = ra.rows[i, 0], rb.rows[i, 0]
        for _ in range(5):  # points on each side (world frame), in the MPC's coordinates e = p − p_ref
            x = _project_inside(rng.normal(0.0, 3.0, 3), na, ra.b[i, 0]) + ref_a[i]
            y = _project_inside(rng.normal(0.0, 3.0, 3), nb, rb.b[i, 0]) + ref_b
            gap = float(np.linalg.norm(y - x))
            assert gap >= ra.buffer[i, 0] + rb.buffer[i, 0] - 1e-9
            if not (ra.recovering[0] or rb.recovering[0]):
                assert gap >= d_min + sa + sb - 1e-9
    # far enough apart (beyond what the turned normal costs), the plans themselves are strictly inside
    if mode == "plan":
        far = np.linalg.norm(pb - pa, axis=1) * math.cos(angle) > d_min + 2.0 * sa + 1e-6
        slack = ra.b[:, 0] - np.einsum("ik,ik->i", ra.rows[:, 0], pa - ref_a)
        assert (slack[far] > 0.0).all()


def test_reach_selects_neighbours_and_rows_cover_every_stage() -> None:
    p = np.zeros((N, 3))
    q = np.zeros((3, N, 3))
    q[0, :, 0] = 10.0  # never within reach
    q[1, :, 0] = np.linspace(10.0, 2.5, N)  # within reach at the last stages only
    q[2, :, 1] = 1.5
    out = separating_rows(p, q, 0.5, reach=3.0, deadlock_angle=0.0)
    assert out.neighbours.tolist() == [1, 2]
    assert out.rows.shape == (N, 2, 3)
    np.testing.assert_allclose(out.rows[:, 0], np.tile([1.0, 0.0, 0.0], (N, 1)))
    np.testing.assert_allclose(out.b[:, 0], 0.5 * q[1, :, 0] - 0.25)  # the midpoint less d_min/2
    np.testing.assert_allclose(out.b[:, 1], 0.75 - 0.25)
    empty = separating_rows(p, np.zeros((0, N, 3)), 0.5, reach=3.0)
    assert empty.rows.shape == (N, 0, 3) and empty.b.shape == (N, 0)


def test_deadlock_rule_turns_counter_clockwise_and_keeps_vertical_normals() -> None:
    p = np.zeros((N, 3))
    q = np.zeros((2, N, 3))
    q[0, :, 0] = 2.0  # ahead along +x
    q[1, :, 2] = 2.0  # above
    out = separating_rows(p, q, 0.5, reach=5.0, deadlock_angle=0.2)
    n = out.rows[0, 0]
    np.testing.assert_allclose(n, [math.cos(0.2), math.sin(0.2), 0.0], atol=1e-15)  # turned counter-clockwise
    np.testing.assert_allclose(out.rows[:, 1], np.tile([0.0, 0.0, 1.0], (N, 1)))


def test_a_pair_too_close_ramps_its_buffer_and_keeps_the_plan_inside_its_first_row() -> None:
    p = np.zeros((N, 3))
    q = np.zeros((1, N, 3))
    q[0, :, 0] = 0.3  # 0.3 m apart, d_min 1 m
    out = separating_rows(p, q, 1.0, 0.1, reach=5.0, deadlock_angle=0.0)
    assert out.recovering.tolist() == [True]
    beta = 0.5 + 0.1
    start = (1.0 - RECOVERY_SLACK) * 0.15
    np.testing.assert_allclose(out.buffer[:, 0], start + (beta - start) * np.arange(N) / (N - 1))
    assert out.buffer[-1, 0] == pytest.approx(beta)
    slack = out.b[:, 0] - out.rows[:, 0] @ np.zeros(3)
    assert slack[0] > 0.0  # the current plan is strictly inside the first stage's row
    coincide = separating_rows(p, np.zeros((1, N, 3)), 1.0, reach=5.0, own_id=2, neighbour_ids=[5])
    other = separating_rows(p, np.zeros((1, N, 3)), 1.0, reach=5.0, own_id=5, neighbour_ids=[2])
    np.testing.assert_allclose(coincide.rows, -other.rows)  # the tie broken by the ids, opposite planes


@pytest.mark.parametrize("kw, match", [
    (dict(own_plan=np.zeros((N, 2))), "own_plan must have shape"),
    (dict(neighbour_plans=np.zeros((1, N - 1, 3))), "neighbour_plans must have shape"),
    (dict(neighbour_plans=np.full((1, N, 3), np.nan)), "neighbour_plans must be finite"),
    (dict(d_min=0.0), "d_min must be positive"),
    (dict(reach=-1.0), "reach must be positive"),
    (dict(sigma=-0.1), "sigma must be ≥ 0"),
    (dict(sigma=[0.1, 0.2]), "sigma must have shape"),
    (dict(reference=np.zeros(2)), "reference must be"),
    (dict(mode="grid"), "mode must be"),
    (dict(deadlock_angle=1.0), "deadlock_angle must be in"),
    (dict(neighbour_ids=[0]), "neighbour_ids must be"),
    (dict(own_plan="here"), "own_plan must be an array"),
    (dict(reference={"z": 17}), "reference must be"),
    (dict(own_id=1.5), "own_id must be an integer"),
])
def test_bad_arguments_are_one_line_errors(kw, match) -> None:
    args = dict(own_plan=np.zeros((N, 3)), neighbour_plans=np.ones((1, N, 3)), d_min=0.5, reach=3.0)
    args.update(kw)
    with pytest.raises(ValueError, match=match) as e:
        separating_rows(**args)
    assert "\n" not in str(e.value)


def _swap(angle: float, steps: int = 40) -> tuple[np.ndarray, float, int]:
    """Two vehicles swap places head-on along x (references 2 m apart, the same height), each planning with
    the other's shared plan (shifted one stage); returns the positions (steps, 2, 3), the closest approach
    and the steps with a fallback."""
    cfg = MPCConfig()
    refs = [np.array([1.0, 0.0, 17.0]), np.array([-1.0, 0.0, 17.0])]
    mpcs = [BarrierMPC(cfg, max_extra_rows=1) for _ in refs]
    xs = []
    for k in range(2):
        x = np.zeros(9)
        x[POS] = refs[1 - k] - refs[k]  # at the other's reference
        xs.append(x)
    plans = [np.tile(refs[1 - k], (N, 1)) for k in range(2)]  # world positions, held until the first solve
    track, fallbacks = np.zeros((steps, 2, 3)), 0
    for t in range(steps):
        res = []
        for k in range(2):
            rows = separating_rows(plans[k], plans[1 - k][None], D_MIN, 0.0, reach=5.0, reference=refs[k],
                                   deadlock_angle=angle, own_id=k, neighbour_ids=[1 - k])
            res.append(mpcs[k].control(xs[k], extra_rows=rows.rows, extra_b=rows.b))
            fallbacks += res[k].fallback
        for k in range(2):
            xs[k] = mpcs[k].advance(xs[k], res[k].u)
            pos = res[k].solve.states[:, POS] + refs[k]
            plans[k] = np.vstack([pos[1:], pos[-1:]])  # shared, shifted to the next step
            track[t, k] = xs[k][POS] + refs[k]
    closest = float(np.linalg.norm(track[:, 0] - track[:, 1], axis=1).min())
    return track, closest, fallbacks


D_MIN = 0.6


def test_the_deadlock_rule_lets_a_head_on_pair_pass() -> None:
    """Without the rule the pair stops face to face (a symmetric deadlock: the same distance for 20 steps);
    with it both keep right, pass, and stay on the far side, never closer than d_min."""
    track, closest, fallbacks = _swap(0.2)
    assert fallbacks == 0 and closest >= D_MIN - 1e-6
    assert (track[25:, 0, 0] > 0.9).all() and (track[25:, 1, 0] < -0.9).all()  # passed (x swapped)
    assert track[:, 0, 1].min() < -0.2 and track[:, 1, 1].max() > 0.2  # A (heading +x) went by its right, −y
    stuck, closest0, _ = _swap(0.0)
    assert closest0 >= D_MIN - 1e-6
    assert np.ptp(stuck[15:35, 0, 0]) < 0.02 and np.abs(stuck[15:35, :, 1]).max() < 0.01  # face to face, still
    assert stuck[34, 0, 0] < -0.4  # short of the other's side


def test_plan_at_shifts_a_shared_plan_to_the_readers_stages() -> None:
    from fovmpc.separation import SharedPlan, plan_at

    pts = np.zeros((N + 1, 3))
    pts[:, 0] = np.arange(N + 1) * 0.1  # 1 m/s along x, points 0.1 s apart from t = 2 s
    plan = SharedPlan(4, 2.0, 0.1, pts, 0.1)
    got = plan_at(plan, 2.05, N, 0.1)  # half a stage later: the reader's stages at 2.15, 2.25, ...
    np.testing.assert_allclose(got[:-1, 0], 0.15 + 0.1 * np.arange(N - 1), atol=1e-12)
    assert got[-1, 0] == pytest.approx(1.0)  # beyond the plan's end: its last point held
    np.testing.assert_allclose(plan_at(plan, 1.0, 3, 0.1)[:, 0], 0.0)  # before its start: its first point
    assert not plan.positions.flags.writeable


@pytest.mark.parametrize("kw, match", [
    (dict(d_min=0.0), "separation.d_min must be positive"),
    (dict(reach=0.3), "separation.reach must be ≥ d_min"),
    (dict(max_neighbours=0), "separation.max_neighbours"),
    (dict(latency_s=-0.1), "separation.latency_s"),
    (dict(stale_s=0.0), "separation.stale_s must be positive"),
    (dict(mode="grid"), "separation.mode must be"),
    (dict(deadlock_angle=2.0), "separation.deadlock_angle must be in"),
    (dict(sigma_m=float("nan")), "separation.sigma_m"),
])
def test_separation_config_errors_are_one_line(kw, match) -> None:
    from fovmpc.separation import SeparationConfig

    with pytest.raises(ValueError, match=match) as e:
        SeparationConfig(**kw)
    assert "\n" not in str(e.value)


def test_shared_plan_checks_its_fields() -> None:
    from fovmpc.separation import SharedPlan

    with pytest.raises(ValueError, match="SharedPlan.positions must be finite"):
        SharedPlan(0, 0.0, 0.1, np.full((3, 3), np.nan), 0.0)
    with pytest.raises(ValueError, match="SharedPlan.sigma"):
        SharedPlan(0, 0.0, 0.1, np.zeros((3, 3)), -1.0)
    with pytest.raises(ValueError, match="SharedPlan.vehicle must be an integer"):
        SharedPlan(True, 0.0, 0.1, np.zeros((3, 3)), 0.0)

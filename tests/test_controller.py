"""The pipeline on a tiny truth loop: a double integrator flown through Eq. (1), noisy fixes and IMU."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from fovmpc.config import PAPER_Q_DIAG, MPCConfig, config_from_mapping
from fovmpc.controller import Controller, ControllerConfig, ControllerOutput, Regime
from fovmpc.model import INT
from fovmpc.solver import SolveStatus
from fovmpc.sensors.base import ImuReading, PositionFix
from fovmpc.vehicle.attitude import AttitudeLimits, attitude_to_acceleration, rotation_zyx

G = 9.81
DT = 0.01


@dataclass
class Truth:
    """A point mass that realises the attitude command exactly (ideal inner loop), plus a push."""

    p: np.ndarray
    v: np.ndarray
    yaw: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    thrust: float = G
    push: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def accel(self) -> np.ndarray:
        return attitude_to_acceleration(self.roll, self.pitch, self.yaw, self.thrust) + self.push

    def imu(self, t: float, rng: np.random.Generator, noise: float = 0.1) -> ImuReading:
        R = rotation_zyx(self.roll, self.pitch, self.yaw)
        f = R.T @ (self.accel() + [0.0, 0.0, G]) + rng.normal(0.0, noise, 3)
        return ImuReading(t, f, np.zeros(3), np.array([self.roll, self.pitch, self.yaw]))

    def fly(self, out: ControllerOutput, dt: float) -> None:
        c = out.command
        self.roll, self.pitch, self.thrust = c.roll, c.pitch, c.thrust_acc
        a = self.accel()
        self.p = self.p + dt * self.v + 0.5 * dt * dt * a
        self.v = self.v + dt * a
        self.yaw += dt * c.yaw_rate


def run(
    ctrl: Controller,
    truth: Truth,
    seconds: float,
    rng: np.random.Generator,
    fix_std: float = 0.25,
    fix_ok=lambda t: True,
    t0: float = 0.0,
) -> list[ControllerOutput]:
    outs = []
    for k in range(int(round(seconds / DT))):
        t = t0 + k * DT
        fix = PositionFix(t, truth.p + rng.normal(0.0, fix_std, 3)) if fix_ok(t) else None
        out = ctrl.step(t, fix, truth.imu(t, rng))
        truth.fly(out, DT)
        outs.append(out)
    return outs


def start(cfg: ControllerConfig, rng: np.random.Generator, p0=(1.2, -0.8, 17.6), v0=(0.4, 0.2, -0.2)) -> tuple[Controller, Truth]:
    truth = Truth(np.array(p0, float), np.array(v0, float), yaw=0.3)
    ctrl = Controller(cfg)
    ctrl.reset(truth.p + rng.normal(0.0, 0.25, 3), yaw=truth.yaw)
    return ctrl, truth


# ---------------------------------------------------------------------- configuration
def test_config_defaults_and_derived_attitude_limits() -> None:
    cfg = ControllerConfig()
    assert cfg.rate_hz == 100.0 and cfg.period_s == pytest.approx(0.01)
    assert cfg.use_estimator and cfg.disturbance == "offset_free" and cfg.fix_timeout_s == 0.2
    np.testing.assert_array_equal(np.diag(cfg.mpc.Q), np.tile([20.0, 4.0, 0.01], 3))  # the flight weights
    assert cfg.mpc.barrier == "recentred"
    lim = AttitudeLimits.from_input_bounds(cfg.mpc.u_min, cfg.mpc.u_max)
    assert cfg.limits.max_tilt == lim.max_tilt and cfg.limits.thrust_max == lim.thrust_max
    narrow = ControllerConfig(mpc=MPCConfig(u_min=(-2, -2, -2), u_max=(2, 2, 2)))
    assert narrow.limits.thrust_max == pytest.approx(math.sqrt(8 + (G + 2) ** 2))


def test_config_from_mapping_nested_and_round_trip() -> None:
    data = {
        "rate_hz": 50.0,
        "mpc": {"horizon": 8, "fov": {"z_min": 15.0}},
        "kalman": {"position_std": 0.1},
        "attitude": {"yaw_gain": 2.0},
        "disturbance": "feedforward",
    }
    cfg = ControllerConfig.from_mapping(data)
    assert cfg.mpc.horizon == 8 and cfg.mpc.fov.z_min == 15.0
    assert cfg.kalman.position_std == 0.1 and cfg.limits.yaw_gain == 2.0
    assert cfg.limits.thrust_min == pytest.approx(G - 5.0)  # the rest still derived from the MPC box
    again = config_from_mapping(ControllerConfig, cfg.to_dict(), "controller")
    assert again.to_dict() == cfg.to_dict()


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"rate": 100.0}, "controller: unknown key"),
        ({"mpc": {"horizn": 3}}, r"controller.mpc: unknown key\(s\) 'horizn'"),
        ({"kalman": {"pos_std": 1.0}}, "controller.kalman: unknown key"),
        ({"attitude": {"tilt": 1.0}}, "ControllerConfig.attitude: unknown key"),
        ({"attitude": {"max_tilt": 2.0}}, "AttitudeLimits.max_tilt"),
        ({"rate_hz": -1.0}, "ControllerConfig.rate_hz"),
        ({"fix_timeout_s": 0.0}, "ControllerConfig.fix_timeout_s"),
        ({"use_estimator": "yes"}, "ControllerConfig.use_estimator"),
        ({"offset_free": True}, r"^controller.offset_free is gone: use disturbance = "),
        ({"disturbance_compensation": False}, r"^controller.disturbance_compensation is gone: use disturbance = "),
        ({"disturbance": "on"}, "ControllerConfig.disturbance must be one of"),
        ({"disturbance_time_constant": -0.1}, "ControllerConfig.disturbance_time_constant"),
        ({"yaw_des": float("nan")}, "ControllerConfig.yaw_des"),
        ({"mpc": 3}, "controller.mpc must be a table"),
    ],
)
def test_config_errors_name_the_field(data: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerConfig.from_mapping(data)


@pytest.mark.parametrize("old", ["disturbance_compensation", "offset_free"])
def test_the_old_disturbance_booleans_name_the_new_key_in_the_constructor(old: str) -> None:
    with pytest.raises(ValueError, match=rf"^ControllerConfig.{old} is gone: use disturbance = "):
        ControllerConfig(**{old: True})


def test_config_from_mapping_via_the_generic_helper() -> None:
    with pytest.raises(ValueError, match=r"controller.mpc: unknown key\(s\) 'horizn'"):
        config_from_mapping(ControllerConfig, {"mpc": {"horizn": 3}}, "controller")
    with pytest.raises(ValueError, match=r"controller.mpc.fov: unknown key\(s\) 'zmax'"):
        config_from_mapping(ControllerConfig, {"mpc": {"fov": {"zmax": 3}}}, "controller")
    with pytest.raises(ValueError, match="ControllerConfig.mpc must be an MPCConfig"):
        ControllerConfig(mpc=3)


# ---------------------------------------------------------------------- closed loop
def test_hovers_inside_the_field_of_view_with_noisy_fixes() -> None:
    rng = np.random.default_rng(21)
    cfg = ControllerConfig()
    ctrl, truth = start(cfg, rng)
    outs = []
    margins = []
    for k in range(1500):  # 15 s
        outs += run(ctrl, truth, DT, rng, t0=k * DT)
        margins.append(cfg.mpc.fov.margin(truth.p))
    assert min(margins) > 0.5
    assert not any(o.safe_mode for o in outs)
    solved = np.mean([o.control is not None and not o.control.fallback for o in outs])
    assert solved > 0.99
    tail = np.array([o.position_estimate for o in outs[-500:]])
    est_err = np.array([o.position_estimate for o in outs[-1:]]) - truth.p
    assert np.linalg.norm(est_err) < 0.2
    assert np.sqrt(np.mean(np.sum((tail - cfg.mpc.reference) ** 2, axis=1))) < 1.0
    assert abs(truth.yaw) < 0.05  # the yaw law brought ψ to ψ_des = 0
    last = outs[-1]
    assert last.state.shape == (9,) and last.disturbance.shape == (9,) and last.u.shape == (3,)
    np.testing.assert_allclose(last.state[[0, 3, 6]], last.position_estimate - cfg.mpc.reference)
    assert not last.command.saturated


def test_perfect_measurement_mode_differentiates_the_fixes() -> None:
    rng = np.random.default_rng(22)
    cfg = ControllerConfig(use_estimator=False)
    ctrl, truth = start(cfg, rng)
    ctrl.reset(truth.p, truth.v, yaw=truth.yaw)
    margins, vel_err = [], []
    for k in range(800):
        t = k * DT
        p_before, v_before = truth.p.copy(), truth.v.copy()
        out = ctrl.step(t, PositionFix(t, truth.p.copy()), truth.imu(t, rng))
        if k > 0:
            np.testing.assert_array_equal(out.position_estimate, p_before)
            vel_err.append(np.abs(out.velocity_estimate - v_before).max())
        truth.fly(out, DT)
        margins.append(cfg.mpc.fov.margin(truth.p))
    assert min(margins) > 0.5
    assert max(vel_err) < 0.05  # backward difference: error ≈ dt/2·|a|
    # between fixes the position is extrapolated with the differenced velocity
    out = ctrl.step(800 * DT, None, truth.imu(800 * DT, rng))
    assert np.linalg.norm(out.position_estimate - truth.p) < 0.01


def test_dropout_regimes_predict_then_brake_then_recover() -> None:
    """No fix from 3 s to 5 s: TRACKING until the fix is 0.2 s old, PREDICTING (MPC on the prediction,
    faces shrunk by a growing margin) until it is 1.5 s old, then BRAKING until the next fix."""
    rng = np.random.default_rng(23)
    cfg = ControllerConfig(disturbance="none")  # the braking law without the disturbance term (checked below)
    ctrl, truth = start(cfg, rng, v0=(0.1, 0.0, 0.0))
    gap = (3.0, 5.0)
    outs = run(ctrl, truth, 7.0, rng, fix_ok=lambda t: not (gap[0] <= t < gap[1]))
    times = np.array([o.time for o in outs])
    regime = np.array([int(o.regime) for o in outs])
    last_fix = 2.99
    expect = np.where(
        (times > last_fix + cfg.fix_timeout_s + 1e-9) & (times < gap[1]),
        np.where(times > last_fix + cfg.dropout_limit_s + 1e-9, Regime.BRAKING, Regime.PREDICTING),
        Regime.TRACKING,
    )
    np.testing.assert_array_equal(regime, expect)
    np.testing.assert_array_equal([o.safe_mode for o in outs], regime == Regime.BRAKING)
    predicting = [o for o in outs if o.regime is Regime.PREDICTING]
    braking = [o for o in outs if o.regime is Regime.BRAKING]
    assert len(predicting) > 100 and len(braking) > 40
    # the MPC keeps flying the prediction, with a face shrink that grows with the covariance
    assert all(o.control is not None for o in predicting)
    shrink = np.array([o.tightening_m for o in predicting])
    assert shrink[0] > 0.0 and np.all(np.diff(shrink) > 0.0)
    assert all(o.tightening_m == 0.0 for o in outs if o.regime is Regime.TRACKING)
    k_sigma = cfg.tighten_k * np.sqrt(ctrl.kf.P[0, 0])  # sanity of the units at the end (not in the gap)
    assert k_sigma < 0.1
    # braking: no solve, u = clip(−v̂/τ) within the input box, the integral frozen
    for o in braking:
        assert o.control is None
        np.testing.assert_allclose(
            o.u, np.clip(-o.velocity_estimate / cfg.brake_time_constant_s, cfg.mpc.u_min, cfg.mpc.u_max)
        )
    np.testing.assert_array_equal(braking[0].state[INT], braking[-1].state[INT])
    assert np.linalg.norm(braking[-1].velocity_estimate) < np.linalg.norm(braking[0].velocity_estimate) + 1e-9
    first_back = next(o for o in outs if o.time >= gap[1])
    assert first_back.regime is Regime.TRACKING and first_back.control is not None and first_back.fix_age_s == 0.0
    assert all(cfg.mpc.fov.contains(o.position_estimate) for o in outs[-100:])
    assert cfg.mpc.fov.contains(truth.p)


def test_braking_stops_the_vehicle_and_holds() -> None:
    """Fixes lost, then a 0.4 s shove (seen by the IMU only): the safe behaviour drives the velocity
    to zero within the input box and holds a hover."""
    rng = np.random.default_rng(31)
    cfg = ControllerConfig(dropout_limit_s=0.2)  # brake as soon as the fix is missing
    ctrl, truth = start(cfg, rng, p0=(0.0, 0.0, 17.0), v0=(0.0, 0.0, 0.0))
    run(ctrl, truth, 1.0, rng, fix_std=0.01)
    outs = []
    for k in range(300):
        t = 1.0 + k * DT
        truth.push = np.array([6.0, -4.0, 2.0]) if 1.3 <= t < 1.7 else np.zeros(3)
        out = ctrl.step(t, None, truth.imu(t, rng, noise=0.01))
        truth.fly(out, DT)
        outs.append(out)
    speed_after_shove = max(np.linalg.norm(o.velocity_estimate) for o in outs)
    assert speed_after_shove > 0.5
    assert all(o.regime is Regime.BRAKING for o in outs[25:])
    assert np.linalg.norm(truth.v) < 0.05 and np.linalg.norm(outs[-1].velocity_estimate) < 0.05
    assert all(np.all(o.u >= cfg.mpc.u_min) and np.all(o.u <= cfg.mpc.u_max) for o in outs)
    np.testing.assert_allclose(outs[-1].command.thrust_acc, G, atol=0.2)  # holding: level hover
    assert cfg.mpc.fov.contains(truth.p)


def test_predicting_brakes_when_the_shrunken_view_cannot_hold_the_vehicle() -> None:
    """A poor IMU (σ_a = 5 m/s² in the filter): through a dropout the 2σ shrink of the faces grows past
    what the 3 m height band can hold; phase I proves that no trajectory stays inside the shrunken view
    and the controller brakes long before the limit."""
    rng = np.random.default_rng(32)
    cfg = ControllerConfig(dropout_limit_s=5.0, kalman={"accel_std": 5.0, "position_std": 0.01})
    ctrl, truth = start(cfg, rng, p0=(0.0, 0.0, 17.0), v0=(0.0, 0.0, 0.0))
    ctrl.reset(truth.p, truth.v, yaw=truth.yaw)
    outs = run(ctrl, truth, 4.0, rng, fix_std=0.01, fix_ok=lambda t: t < 0.5)
    regimes = [o.regime for o in outs]
    assert Regime.PREDICTING in regimes and regimes[-1] is Regime.BRAKING
    k = regimes.index(Regime.BRAKING)
    assert outs[k].time < 0.5 + cfg.dropout_limit_s - 1.0
    assert outs[k].control is not None and outs[k].control.solve.status is SolveStatus.INFEASIBLE
    assert outs[k - 1].regime is Regime.PREDICTING and outs[k - 1].tightening_m > 0.5
    assert all(o.regime is Regime.BRAKING for o in outs[k:])  # latched until the next fix


def test_se3_law_flies_the_same_pipeline() -> None:
    pytest.importorskip("rotorpy")
    rng = np.random.default_rng(33)
    cfg = ControllerConfig(law="se3")
    ctrl, truth = start(cfg, rng)
    outs = run(ctrl, truth, 4.0, rng, fix_std=0.01)
    assert all(o.control is None and o.regime is Regime.TRACKING for o in outs)
    assert all(np.all(o.u >= cfg.mpc.u_min) and np.all(o.u <= cfg.mpc.u_max) for o in outs)
    assert np.linalg.norm(truth.p - cfg.mpc.reference) < 0.1


@pytest.mark.parametrize(
    "over, match",
    [
        ({"dropout_limit_s": 0.1}, "ControllerConfig.dropout_limit_s must be ≥ fix_timeout_s"),
        ({"tighten_k": -1.0}, "ControllerConfig.tighten_k"),
        ({"brake_time_constant_s": 0.0}, "ControllerConfig.brake_time_constant_s"),
        ({"law": "lqr"}, "ControllerConfig.law"),
    ],
)
def test_dropout_settings_are_validated(over, match) -> None:
    with pytest.raises(ValueError, match=match):
        ControllerConfig(**over)


def test_filter_covariance_grows_in_safe_mode() -> None:
    rng = np.random.default_rng(24)
    ctrl, truth = start(ControllerConfig(), rng)
    run(ctrl, truth, 1.0, rng)
    p_before = np.trace(ctrl.kf.P[:3, :3])
    run(ctrl, truth, 0.5, rng, fix_ok=lambda t: False, t0=1.0)
    assert np.trace(ctrl.kf.P[:3, :3]) > 2 * p_before


def test_no_fix_ever_after_reset_goes_safe() -> None:
    rng = np.random.default_rng(25)
    ctrl, truth = start(ControllerConfig(), rng)
    outs = run(ctrl, truth, 2.0, rng, fix_ok=lambda t: False)
    assert not outs[0].safe_mode and outs[0].fix_age_s == 0.0  # the reset counts as a fix at the first t
    assert outs[-1].safe_mode


def test_disturbance_compensation_recovers_a_constant_push() -> None:
    rng = np.random.default_rng(26)
    cfg = ControllerConfig(disturbance="feedforward", disturbance_time_constant=0.5)
    ctrl, truth = start(cfg, rng)
    truth.push = np.array([0.6, -0.4, 0.3])
    outs = run(ctrl, truth, 8.0, rng)
    err = np.linalg.norm(ctrl.disturbance.acceleration - truth.push) / np.linalg.norm(truth.push)
    assert err < 0.10
    np.testing.assert_allclose(outs[-1].disturbance, ctrl.mpc.model.B @ ctrl.disturbance.acceleration)
    assert all(cfg.mpc.fov.contains(o.position_estimate) for o in outs)
    assert cfg.mpc.fov.contains(truth.p)


@pytest.mark.parametrize("offset_free", [True, False])
def test_offset_free_holds_the_reference_against_a_steady_push(offset_free: bool) -> None:
    """The input cost centred on ``−d̂`` leaves no offset from a steady push; centred on 0 it does."""
    rng = np.random.default_rng(29)
    # the paper's weights (Q_e = 1): with the input cost on u itself the offset is large enough to see
    cfg = ControllerConfig(mpc=MPCConfig(Q=np.tile(PAPER_Q_DIAG, 3)),
                           disturbance="offset_free" if offset_free else "feedforward")
    ctrl, truth = start(cfg, rng, p0=cfg.mpc.reference, v0=(0.0, 0.0, 0.0))
    truth.push = np.array([0.8, -0.4, 0.0])
    run(ctrl, truth, 4.0, rng, fix_std=0.01)
    outs = run(ctrl, truth, 2.0, rng, fix_std=0.01, t0=4.0)
    offset = np.mean([o.position_estimate for o in outs], axis=0) - cfg.mpc.reference
    if offset_free:
        assert np.linalg.norm(offset) < 0.03
        np.testing.assert_allclose(np.mean([o.u for o in outs], axis=0), -truth.push, atol=0.05)
    else:
        assert offset[0] > 0.2 and offset[1] < -0.1  # downwind, until the slow integral removes it


def test_without_imu_the_applied_input_drives_the_prediction() -> None:
    rng = np.random.default_rng(27)
    cfg = ControllerConfig()
    ctrl, truth = start(cfg, rng)
    margins = []
    for k in range(600):
        t = k * DT
        out = ctrl.step(t, PositionFix(t, truth.p + rng.normal(0.0, 0.25, 3)), None)
        truth.fly(out, DT)
        margins.append(cfg.mpc.fov.margin(truth.p))
    assert min(margins) > 0.3
    np.testing.assert_array_equal(out.disturbance, 0.0)  # no IMU: no Eq. (8) sample


def test_invalid_inputs() -> None:
    rng = np.random.default_rng(28)
    ctrl, truth = start(ControllerConfig(), rng)
    ctrl.step(0.0, None, truth.imu(0.0, rng))
    with pytest.raises(ValueError, match="t must not decrease"):
        ctrl.step(-0.01, None, None)
    with pytest.raises(ValueError, match="p_meas must be finite"):
        ctrl.step(0.01, PositionFix(0.01, np.array([np.nan, 0.0, 17.0])), None)
    bad_imu = ImuReading(0.02, np.array([np.nan, 0, G]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="imu must be finite"):
        ctrl.step(0.02, None, bad_imu)
    with pytest.raises(ValueError, match="imu.attitude must have shape"):
        ctrl.step(0.03, None, ImuReading(0.03, np.zeros(3), np.zeros(3), np.zeros(2)))

    skip = Controller(ControllerConfig(kalman={"skip_invalid": True}))
    skip.reset(truth.p)
    skip.step(0.0, PositionFix(0.0, np.array([np.nan, 0.0, 17.0])), bad_imu)
    out = skip.step(0.01, PositionFix(0.01, truth.p), truth.imu(0.01, rng))
    assert (skip.fix_rejected, skip.imu_rejected) == (1, 1)
    assert out.control is not None and not out.safe_mode

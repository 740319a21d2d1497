"""The pipeline on a tiny truth loop: a double integrator flown through Eq. (1), noisy fixes and IMU."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from fovmpc.config import MPCConfig, config_from_mapping
from fovmpc.controller import Controller, ControllerConfig, ControllerOutput
from fovmpc.model import INT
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
    assert cfg.use_estimator and not cfg.disturbance_compensation and cfg.fix_timeout_s == 0.2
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
        "disturbance_compensation": True,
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
        ({"disturbance_time_constant": -0.1}, "ControllerConfig.disturbance_time_constant"),
        ({"yaw_des": float("nan")}, "ControllerConfig.yaw_des"),
        ({"mpc": 3}, "controller.mpc must be a table"),
    ],
)
def test_config_errors_name_the_field(data: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerConfig.from_mapping(data)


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


def test_safe_mode_after_timeout_and_recovery() -> None:
    rng = np.random.default_rng(23)
    cfg = ControllerConfig()
    ctrl, truth = start(cfg, rng, v0=(0.1, 0.0, 0.0))
    gap = (3.0, 3.5)
    outs = run(ctrl, truth, 6.0, rng, fix_ok=lambda t: not (gap[0] <= t < gap[1]))
    times = np.array([o.time for o in outs])
    safe = np.array([o.safe_mode for o in outs])
    # last fix fused at t = 2.99: safe once the age exceeds 0.2 s
    np.testing.assert_array_equal(safe, (times > 2.99 + 0.2 + 1e-9) & (times < gap[1]))
    in_gap = [o for o in outs if o.safe_mode]
    assert len(in_gap) > 20
    for o in in_gap:
        c = o.command
        assert (c.roll, c.pitch, c.yaw_rate, c.thrust_acc) == (0.0, 0.0, 0.0, G)
        assert o.control is None and o.fix_age_s > cfg.fix_timeout_s
        np.testing.assert_array_equal(o.u, 0.0)
    # the integral is frozen in safe mode
    np.testing.assert_array_equal(in_gap[0].state[INT], in_gap[-1].state[INT])
    # the filter kept predicting: its covariance grew through the gap
    first_back = next(o for o in outs if o.time >= gap[1])
    assert not first_back.safe_mode and first_back.control is not None and first_back.fix_age_s == 0.0
    assert all(not o.safe_mode for o in outs if o.time >= gap[1])
    assert all(cfg.mpc.fov.contains(o.position_estimate) for o in outs[-100:])
    assert cfg.mpc.fov.contains(truth.p)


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
    outs = run(ctrl, truth, 0.5, rng, fix_ok=lambda t: False)
    assert not outs[0].safe_mode and outs[0].fix_age_s == 0.0  # the reset counts as a fix at the first t
    assert outs[-1].safe_mode


def test_disturbance_compensation_recovers_a_constant_push() -> None:
    rng = np.random.default_rng(26)
    cfg = ControllerConfig(disturbance_compensation=True, disturbance_time_constant=0.5)
    ctrl, truth = start(cfg, rng)
    truth.push = np.array([0.6, -0.4, 0.3])
    outs = run(ctrl, truth, 8.0, rng)
    err = np.linalg.norm(ctrl.disturbance.acceleration - truth.push) / np.linalg.norm(truth.push)
    assert err < 0.10
    np.testing.assert_allclose(outs[-1].disturbance, ctrl.mpc.model.B @ ctrl.disturbance.acceleration)
    assert all(cfg.mpc.fov.contains(o.position_estimate) for o in outs)
    assert cfg.mpc.fov.contains(truth.p)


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

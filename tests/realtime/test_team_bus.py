"""A team over the bus (docs/teams.md "Over the bus"): ``plan_t`` on the signed ``FOVMPC_PLAN`` channel, one
controller node per vehicle, the team's lockstep simulator; ``fovmpc hil`` of a team file gives ``fovmpc run``'s
team record, and a vehicle whose controller node is killed is held with the conservative buffer."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("lcm")

from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import plan_t  # noqa: E402
from fovmpc.realtime.plans import PlanBook, share_every  # noqa: E402
from fovmpc.realtime.signing import Signer, Verifier, new_key  # noqa: E402
from fovmpc.realtime.team_hil import run_team_hil  # noqa: E402
from fovmpc.runs.log import RunLog  # noqa: E402
from fovmpc.runs.scenario import load_scenario  # noqa: E402
from fovmpc.runs.team import run_team  # noqa: E402
from fovmpc.separation import SeparationConfig, SharedPlan  # noqa: E402
from fovmpc.vehicle.base import AttitudeCommand  # noqa: E402

TIMING = {"solve_time_s"}  # wall time of each solve: the one field two runs cannot share

SWAP2 = """
name = "swap2"
plant = "linear"
duration = {duration}
seed = 5

[controller]
use_estimator = true
rate_hz = 100.0

[noise]
position_std = 0.02
position_rate_hz = 100.0
accel_std = 0.1
gyro_std = 0.005

[separation]
d_min = 0.6
reach = 2.5
share_rate_hz = 20.0
latency_s = 0.03
stale_s = 0.5

[[vehicles]]
name = "a"
reference = [1.2, 0.0, 17.0]
initial.position = [-1.2, 0.0, 17.0]

[[vehicles]]
name = "b"
reference = [-1.2, 0.0, 17.0]
initial.position = [1.2, 0.0, 17.0]
"""


def _plan(vehicle: int = 1, n: int = 6, seed: int = 0) -> SharedPlan:
    rng = np.random.default_rng(seed)
    return SharedPlan(vehicle, 0.25, 0.1, rng.normal(size=(n, 3)) + [0.0, 0.0, 17.0], 0.07)


def _signed(signer: Signer, m: plan_t) -> bytes:
    return signer.sign(msgs.CHANNEL_PLAN, m)


# ---------------------------------------------------------------------------------------------- plan_t

@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 40), vehicle=st.integers(0, 7), seed=st.integers(0, 2**16),
       pub=st.floats(0.0, 1e4, allow_nan=False))
def test_plan_round_trip(n: int, vehicle: int, seed: int, pub: float) -> None:
    plan = _plan(vehicle, n, seed)
    key = new_key()
    data = _signed(Signer(key, 7), msgs.plan_to_lcm(plan, 1_000_000 + 5, 3, pub))
    inbox = msgs.Inbox(Verifier(key))
    m = inbox.receive(msgs.CHANNEL_PLAN, data)
    assert m is not None, inbox.rejections.as_dict()
    got = msgs.plan_from_lcm(m)
    assert got.vehicle == plan.vehicle and got.time == plan.time and got.dt == plan.dt and got.sigma == plan.sigma
    assert np.array_equal(got.positions, plan.positions)  # doubles travel exactly
    assert (m.tick, m.publish_time) == (3, pub)


def _bad(change: Any) -> plan_t:
    m = msgs.plan_to_lcm(_plan(), 1_000_000, 0, 0.0)
    change(m)
    return m


BAD = {
    "nan position": (lambda m: m.positions[2].__setitem__(1, math.nan), "non-finite"),
    "inf sigma": (lambda m: setattr(m, "sigma", math.inf), "non-finite"),
    "negative sigma": (lambda m: setattr(m, "sigma", -0.1), "range"),
    "zero dt": (lambda m: setattr(m, "dt", 0.0), "range"),
    "far position": (lambda m: m.positions[0].__setitem__(0, 2e4), "range"),
    "vehicle id": (lambda m: setattr(m, "vehicle", 5000), "range"),
    "n too large": (lambda m: (setattr(m, "n", 2000), setattr(m, "positions", [[0.0, 0.0, 17.0]] * 2000)), "range"),
    "tick": (lambda m: setattr(m, "tick", -5), "range"),
    "zero utime": (lambda m: setattr(m, "utime", 0), "range"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_plans_are_refused_and_counted(case: str) -> None:
    change, reason = BAD[case]
    key = new_key()
    inbox = msgs.Inbox(Verifier(key))
    assert inbox.receive(msgs.CHANNEL_PLAN, _signed(Signer(key, 3), _bad(change))) is None
    assert inbox.rejections.as_dict() == {msgs.CHANNEL_PLAN: {reason: 1}}


def test_unsigned_forged_replayed_and_garbled_plans_never_reach_the_controller() -> None:
    key = new_key()
    sep = SeparationConfig()
    inbox = msgs.Inbox(Verifier(key))
    book = PlanBook(0, 3, sep, 0.01, inbox)
    signer = Signer(key, 11)
    good = _signed(signer, msgs.plan_to_lcm(_plan(1), 1_000_000, -1, 0.0))
    unsigned = msgs.plan_to_lcm(_plan(2), 1_000_000, -1, 0.0).encode()
    forged = bytearray(_signed(Signer(new_key(), 12), msgs.plan_to_lcm(_plan(2), 1_000_000, -1, 0.0)))
    tampered = bytearray(_signed(signer, msgs.plan_to_lcm(_plan(2), 1_000_000, -1, 0.0)))
    tampered[30] ^= 0x01  # a bit of the payload flipped after signing
    foreign = _signed(signer, msgs.plan_to_lcm(_plan(7), 1_000_000, -1, 0.0))  # vehicle 7 of a 3-vehicle team
    own = _signed(signer, msgs.plan_to_lcm(_plan(0), 1_000_000, -1, 0.0))  # echoed back by the bus: ignored
    rng = np.random.default_rng(3)
    for data in (good, good, unsigned, bytes(forged), bytes(tampered), foreign, own, b"", good[:40],
                 bytes(rng.integers(0, 256, 120, dtype=np.uint8)), good + b"\x00"):
        book.on_plan(msgs.CHANNEL_PLAN, data)
    book.drain()
    refused = inbox.rejections.as_dict()[msgs.CHANNEL_PLAN]
    assert refused == {"replayed": 1, "unsigned": 1, "bad-signature": 2, "foreign": 1, "decode": 4}, refused
    nbs = book.neighbours(0, 0.0)
    assert [p.vehicle for p in nbs] == [1]  # only the genuine plan; vehicle 2 never heard of
    assert np.array_equal(nbs[0].positions, _plan(1).positions)


def test_vehicle_channels_share_the_base_types_but_not_the_signatures() -> None:
    ch1, ch2 = msgs.Channels(1), msgs.Channels(2)
    assert (ch1.command, ch2.tick, msgs.Channels().command) == ("FOVMPC_COMMAND.1", "FOVMPC_TICK.2", "FOVMPC_COMMAND")
    assert msgs.base_channel("FOVMPC_IMU.12") == "FOVMPC_IMU"
    for other in ("FOVMPC_IMU.x", "FOVMPC_IMU.", "OTHER.1", "FOVMPC_IMU.1.2", "FOVMPC_IMU.٣"):
        assert msgs.base_channel(other) == other
    with pytest.raises(ValueError, match="vehicle"):
        msgs.Channels(-1)
    key = new_key()
    cmd = msgs.command_to_lcm(AttitudeCommand(0.1, 0.0, 0.0, 9.81), msgs.CommandInfo(utime=5, fix_utime=0, tick=0))
    data = Signer(key, 9).sign(ch1.command, cmd)
    inbox = msgs.Inbox(Verifier(key))
    assert inbox.receive(ch1.command, data) is not None  # the base channel's type and checks
    assert inbox.receive(ch2.command, data) is None  # signed for vehicle 1: refused on vehicle 2's channel
    assert inbox.rejections.as_dict() == {ch2.command: {"bad-signature": 1}}


def test_plan_delivery_follows_run_team() -> None:
    """Published after tick k' (t' = k'·T), delivered at the first tick k > k' with t' + latency ≤ t."""
    sep = SeparationConfig(share_rate_hz=20.0, latency_s=0.03)
    dt = 0.01
    assert share_every(sep, dt) == 5
    book = PlanBook(1, 2, sep, dt, msgs.Inbox())
    assert book.due_tick(0, 0.0) == -1 and book.due_tick(3, 0.03) == 0 and book.due_tick(3, 0.029) == -1
    assert book.due_tick(9, 0.09) == 5 and book.due_tick(8, 0.08) == 5 and book.due_tick(7, 0.07) == 0
    start = SharedPlan(0, 0.0, 0.1, np.tile([1.0, 0.0, 17.0], (4, 1)), 0.05)
    p5 = SharedPlan(0, 0.05, 0.1, np.tile([2.0, 0.0, 17.0], (4, 1)), 0.05)
    for tick, pub, plan in ((-1, 0.0, start), (5, 0.05, p5)):
        book.on_plan(msgs.CHANNEL_PLAN, msgs.plan_to_lcm(plan, 1_000_000 + int(pub * 1e6), tick, pub).encode())
    book.drain()
    assert book.missing(9, 0.09) == []
    assert book.neighbours(7, 0.07)[0].positions[0, 0] == 1.0  # 0.05 + 0.03 > 0.07: not yet
    assert book.neighbours(8, 0.08)[0].positions[0, 0] == 2.0
    assert book.missing(13, 0.13) == [0]  # the plan of tick 10 is due and has not come
    book.mark_silent([0])
    assert book.missing(13, 0.13) == [] and book.silent_events == 1


# ---------------------------------------------------------------------------------------------- over the bus

def _team_file(tmp: Path, duration: float) -> Path:
    p = tmp / "swap2.toml"
    p.write_text(SWAP2.format(duration=duration), encoding="utf-8")
    return p


def _telemetry(log: Path, vehicle: int) -> list[Any]:
    import lcm

    ch = msgs.Channels(vehicle).telemetry
    ev_log = lcm.EventLog(str(log), "r")
    by_tick: dict[int, Any] = {}
    try:
        for ev in ev_log:
            if ev.channel == ch:
                m = msgs.decode(ch, ev.data)
                by_tick.setdefault(int(m.tick), m)  # a tick asked again is answered again, the same
    finally:
        ev_log.close()
    return [by_tick[k] for k in sorted(by_tick)]


class _Attacker(threading.Thread):
    """Publishes unsigned, forged and garbled plans (claiming both vehicles) on the run's bus until stopped."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.url = f"tcpq://127.0.0.1:{port}"
        self.done = threading.Event()
        self.sent = 0

    def run(self) -> None:
        from fovmpc.realtime.transport import Bus, LcmError

        bus = None
        while bus is None and not self.done.is_set():
            try:
                bus = Bus(self.url)
            except LcmError:
                time.sleep(0.05)
        if bus is None:
            return
        rng = np.random.default_rng(7)
        forger = Signer(new_key(), 4242)
        try:
            while not self.done.wait(0.01):
                j = self.sent % 2
                far = SharedPlan(j, 0.0, 0.1, np.tile([0.0, 0.0, 17.0], (21, 1)), 0.0)  # "I am in the middle"
                m = msgs.plan_to_lcm(far, 1_000_000 + 10_000 * self.sent, 0, 0.0)
                kind = self.sent % 3
                data = (m.encode() if kind == 0 else _signed(forger, m) if kind == 1
                        else bytes(rng.integers(0, 256, 200, dtype=np.uint8)))
                try:
                    bus.publish(msgs.CHANNEL_PLAN, data)
                except (OSError, LcmError):  # the run is over and its broker gone
                    break
                self.sent += 1
        finally:
            bus.close()


def test_lockstep_team_over_the_bus_equals_fovmpc_run(tmp_path: Path) -> None:
    """With a third party flooding FOVMPC_PLAN with unsigned, forged and garbled plans, the run is still
    ``run_team``'s to the last bit (but the solve times): every such plan is refused and counted."""
    from fovmpc.realtime.transport import free_port

    src = _team_file(tmp_path, 3.0)
    port = free_port()
    attacker = _Attacker(port)
    attacker.start()
    try:
        summary = run_team_hil(src, tmp_path / "hil", port=port)
    finally:
        attacker.done.set()
        attacker.join(5.0)
    assert attacker.sent > 100
    want = run_team(load_scenario(src))
    for name, lg in zip(want.names, want.logs):
        got = RunLog.load(tmp_path / "hil" / f"{name}.npz")
        assert got.info == lg.info
        for f in dataclasses.fields(RunLog):
            if f.name in TIMING or f.name == "info":
                continue
            a, b = getattr(got, f.name), getattr(lg, f.name)
            assert (a is None) == (b is None), f.name
            if a is not None:
                assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f"), f.name
    ref = want.summary()
    for k, v in ref.items():
        if k != "vehicles":
            assert summary[k] == v, k
    for got_v, want_v in zip(summary["vehicles"], ref["vehicles"]):
        assert {k: x for k, x in got_v.items() if k != "solver"} == {k: x for k, x in want_v.items() if k != "solver"}
    assert summary["min_separation_m"] >= 0.6 and summary["separation_violation_steps"] == 0
    rows = np.array([[t.separation_rows for t in _telemetry(tmp_path / "hil" / "hil.lcmlog", i)] for i in range(2)])
    assert np.array_equal(rows.T, want.rows)  # the rows each vehicle had, tick by tick
    rt = summary["realtime"]
    assert rt["killed"] == {} and rt["lost"] == {} and rt["sim_exit_status"] == 0
    assert set(rt["rejected"]["hil"]) == {msgs.CHANNEL_PLAN}
    assert set(rt["rejected"]["hil"][msgs.CHANNEL_PLAN]) == {"unsigned", "bad-signature", "decode"}
    for name in ("a", "b"):
        line = (tmp_path / "hil" / f"controller_{name}.log").read_text().strip().splitlines()[-1]
        refused = int(line.split("plans_refused=")[1].split(",")[0])
        assert refused >= 50 and "neighbours_silent=0" in line, line
    assert json.loads((tmp_path / "hil" / "summary.json").read_text()) == summary
    assert not (tmp_path / "hil" / "summary.json.incomplete").exists()


def test_a_killed_neighbour_is_held_with_the_conservative_buffer(tmp_path: Path) -> None:
    src = _team_file(tmp_path, 3.0)
    out = tmp_path / "hil"
    summary = run_team_hil(src, out, kill={"b": 0.6}, lockstep_timeout_s=2.0)
    rt = summary["realtime"]
    assert set(rt["killed"]) == {"b"} and rt["killed"]["b"] >= 0.6
    assert set(rt["lost"]) == {"b"} and rt["lost"]["b"] >= rt["killed"]["b"] - 0.02
    assert rt["sim_exit_status"] == 0 and rt["controller_exit_status"]["a"] == 0
    a = RunLog.load(out / "a.npz")
    b = RunLog.load(out / "b.npz")
    assert a.command.shape[0] == 300 and np.isfinite(a.command).all() and np.isfinite(b.command).all()
    lost_k = int(round(rt["lost"]["b"] / 0.01))
    assert b.safe_mode[lost_k:].all() and not a.safe_mode.any()  # b on its failsafe, a flies on
    d = np.linalg.norm(a.true_position - b.true_position, axis=1)
    assert d.min() >= 0.6, d.min()
    tele = _telemetry(out / "hil.lcmlog", 0)
    assert len(tele) == 300
    # from b's last plan going stale (0.5 s) on, a still builds rows against b (held at its plan's last point,
    # its buffer grown) while they are close, and passes it
    stale = np.array([t.separation_rows for t in tele[lost_k + 55:]])
    close = d[lost_k + 55:] < 1.5
    assert close.sum() >= 10 and (stale[close] >= 1).all()
    ctl = (out / "controller_a.log").read_text().strip().splitlines()[-1]
    assert "neighbours_silent=1" in ctl, ctl
    assert np.linalg.norm(a.true_position[-1] - [1.2, 0.0, 17.0]) < np.linalg.norm(a.true_position[0] - [1.2, 0.0, 17.0])


def test_fovmpc_hil_refuses_a_realtime_team_in_one_line(tmp_path: Path) -> None:
    src = _team_file(tmp_path, 1.0)
    proc = subprocess.run([sys.executable, "-m", "fovmpc", "hil", "--scenario", str(src), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "lockstep" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_fovmpc_hil_runs_swarm_three_as_fovmpc_run_does(tmp_path: Path) -> None:
    """The command on a shipped RotorPy team file (0.4 s of it): one line per figure, the records equal."""
    pytest.importorskip("rotorpy")
    from fovmpc.runs.scenario import SCENARIO_DIR

    src = SCENARIO_DIR / "swarm_three.toml"
    out = tmp_path / "hil"
    proc = subprocess.run([sys.executable, "-m", "fovmpc", "hil", "--clock", "lockstep", "--scenario", str(src),
                           "--duration", "0.4", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "3 vehicles, 40 ticks, clock lockstep" in proc.stdout
    assert (out / "team.png").stat().st_size > 10_000
    want = run_team(load_scenario(src).with_duration(0.4))
    for name, lg in zip(want.names, want.logs):
        got = RunLog.load(out / f"{name}.npz")
        assert np.array_equal(got.command, lg.command) and np.array_equal(got.true_position, lg.true_position)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["vehicles_count"] == 3 and summary["min_separation_m"] == want.summary()["min_separation_m"]
    assert {"controller_exit_status", "killed", "lost", "real_time_factor"} <= set(summary["realtime"])
    assert all(s == 0 for s in summary["realtime"]["controller_exit_status"].values())


@pytest.mark.parametrize(("extra", "match"), [
    (["--kill-controller", "zz@1"], "no vehicle 'zz'"),
    (["--kill-controller", "a@-1"], "NAME@S"),
    (["--kill-controller", "a@9"], "must be in"),
    (["--fault", "garbage@1"], "--fault is not supported with a team"),
])
def test_fovmpc_hil_team_options_are_one_line_errors(tmp_path: Path, extra: list[str], match: str) -> None:
    src = _team_file(tmp_path, 1.0)
    proc = subprocess.run([sys.executable, "-m", "fovmpc", "hil", "--clock", "lockstep", "--scenario", str(src),
                           "--out", str(tmp_path / "o"), *extra], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and match in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / "o" / "hil.lcmlog").exists()  # refused before anything started

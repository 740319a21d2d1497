"""The lockstep simulator of a team (docs/teams.md "Over the bus"): :func:`fovmpc.runs.team.run_team`'s loop with
one controller node per vehicle over the bus.

One process flies every vehicle (one world each, as ``run_team``): the team steps in lock, and the order in which
the vehicles step inside a tick is what ``run_team`` does, so one simulator is both simpler and the exact
offline reference (a simulator per vehicle would need a barrier per tick across processes to give the same).
Vehicle ``i``'s controller is a :class:`~fovmpc.realtime.lockstep.RemoteController` on vehicle ``i``'s channels
(:class:`~fovmpc.realtime.messages.Channels`, ``FOVMPC_TICK.i`` …); the plans go from controller node to controller
node on ``FOVMPC_PLAN`` (:mod:`fovmpc.realtime.plans`), not through this process. Before tick 0 it publishes every
vehicle's start position as a plan (``tick = -1``), the mission's knowledge ``run_team`` starts from.

A vehicle whose controller node stops answering (no answer within ``timeout_s``: the node died) is *lost*: from
then on the simulator flies it on its own failsafe (:class:`~fovmpc.vehicle.failsafe.Failsafe`, braking) and no
longer asks its controller; its record shows the steps in safe mode without a solve. The others fly on: their
nodes stop hearing its plans and hold it with the conservative buffer (:mod:`fovmpc.realtime.plans`).

The record is ``run_team``'s :class:`~fovmpc.runs.team.TeamLog` (:func:`fovmpc.runs.team.team_log`): with every
vehicle answering, the same to the last bit but for the solve times.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..controller import ControllerOutput, Regime
from ..runs.loop import VehicleRecorder, vehicle_step
from ..runs.scenario import TeamScenario
from ..runs.team import TeamLog, team_log
from ..separation import SharedPlan
from ..vehicle.attitude import euler_zyx
from ..vehicle.failsafe import Failsafe, FailsafeState
from . import messages as msgs
from .lockstep import LockstepTimeout, RemoteController, sim_utime
from .signing import Signer, Verifier
from .sim_node import build_sim_world
from .transport import Bus

__all__ = ["TeamSimNode", "TeamSimStats"]


@dataclass(frozen=True)
class TeamSimStats:
    """What the team simulator did.

    Attributes
    ----------
    steps : int
        Team steps run.
    commands : tuple of int
        Commands received per vehicle.
    rejected_commands, rejected_telemetry : int
        Commands and telemetry refused (all vehicles).
    lost : dict
        ``{vehicle name: simulated s}``: when each lost vehicle's controller stopped answering.
    """

    steps: int
    commands: tuple[int, ...]
    rejected_commands: int
    rejected_telemetry: int
    lost: dict[str, float] = field(default_factory=dict)


class _Guarded:
    """A vehicle's :class:`RemoteController`; once it times out, the vehicle's failsafe (module docstring)."""

    def __init__(self, remote: RemoteController, world: Any, failsafe: Failsafe) -> None:
        self.remote = remote
        self.world = world
        self.failsafe = failsafe
        self.lost_at: float | None = None
        self.reason = ""
        self._last: ControllerOutput | None = None

    def reset(self, position: Any, velocity: Any = None, time: float | None = None) -> None:
        self.remote.reset(position, velocity, time)

    def barrier(self, x: Any, u: Any) -> Any:
        return self.remote.barrier(x, u)

    def step(self, t: float, fix: Any, imu: Any, robot: Any = None) -> ControllerOutput:
        if self.lost_at is None:
            try:
                out = self.remote.step(t, fix, imu, robot)
                self._last = out
                return out
            except LockstepTimeout as exc:
                self.lost_at, self.reason = float(t), str(exc)
        st = self.world.plant.state()
        cmd = self.failsafe.command(FailsafeState.BRAKE, st.velocity, float(euler_zyx(st.rotation)[2]))
        last = self._last
        pos = st.position.copy() if last is None else last.position_estimate
        vel = st.velocity.copy() if last is None else last.velocity_estimate
        return ControllerOutput(time=float(t), command=cmd, u=np.zeros(3), control=None, position_estimate=pos,
                                velocity_estimate=vel, state=np.zeros(9) if last is None else last.state,
                                disturbance=np.zeros(9) if last is None else last.disturbance,
                                fix_age_s=float("inf") if last is None else last.fix_age_s, safe_mode=True,
                                regime=Regime.BRAKING)


class TeamSimNode:
    """The lockstep simulator of a team (module docstring).

    Parameters
    ----------
    url : str
        LCM URL.
    team : TeamScenario
    key : bytes, optional
        The bus key (ticks, readings and the start plans signed; commands and telemetry verified).
    timeout_s : float
        s of wall time a tick waits for a vehicle's answer before that vehicle is lost.
    seed : int, optional
        Overrides the team's seed (vehicle ``i`` runs with ``seed + i``).
    """

    def __init__(self, url: str, team: TeamScenario, key: bytes | None = None, timeout_s: float = 10.0,
                 seed: int | None = None) -> None:
        if not isinstance(team, TeamScenario):
            raise ValueError(f"TeamSimNode.team must be a TeamScenario, got {team!r}")
        self.url = url
        self.team = team
        self.seed = seed
        self.timeout_s = timeout_s
        self.inbox = msgs.Inbox(Verifier(key))
        self._signer = None if key is None else Signer(key, os.getpid() & 0x7FFFFFFF or 1)
        self.record: TeamLog | None = None
        """The team's record (``run_team``'s :class:`~fovmpc.runs.team.TeamLog`), after :meth:`run`."""

    def _encode(self, channel: str, msg: object) -> bytes:
        return msg.encode() if self._signer is None else self._signer.sign(channel, msg)  # type: ignore[attr-defined]

    def run(self, stop: Callable[[], bool], duration_s: float | None = None, bus: Bus | None = None) -> TeamSimStats:
        """The team's steps (``duration_s``: s of simulated time instead of the team's duration); then
        :attr:`record` holds the record.

        Raises
        ------
        LockstepStopped
            ``stop()`` became true while waiting for an answer.
        """
        team = self.team if duration_s is None else self.team.with_duration(float(duration_s))
        lc = Bus(self.url) if bus is None else bus
        sep = team.separation
        v = len(team.vehicles)
        scs = [team.vehicle_scenario(i, self.seed) for i in range(v)]
        worlds = [build_sim_world(sc, "lockstep") for sc in scs]
        remotes = [RemoteController(lc, sc.controller, self.inbox, self._encode, self.timeout_s, stop,
                                    channels=msgs.Channels(i)) for i, sc in enumerate(scs)]
        ctrls = [_Guarded(r, w, Failsafe()) for r, w in zip(remotes, worlds)]
        recs = [VehicleRecorder(sc, w) for sc, w in zip(scs, worlds)]
        dt = team.control_period
        n = team.steps
        for c, w in zip(ctrls, worlds):
            c.reset(w.initial_position, w.initial_velocity, time=0.0)
        for i, (sc, w) in enumerate(zip(scs, worlds)):  # the mission's start positions (run_team's, exactly)
            p0 = np.tile(np.array(w.initial_position, dtype=np.float64), (sc.mpc.horizon + 1, 1))
            plan = SharedPlan(i, 0.0, sc.mpc.dt, p0, sep.sigma_m)
            m = msgs.plan_to_lcm(plan, sim_utime(0.0), -1, 0.0)
            lc.publish(msgs.CHANNEL_PLAN, self._encode(msgs.CHANNEL_PLAN, m))
        after: list[Any] = [None] * v
        rows = np.zeros((n, v), dtype=np.int64)
        for k in range(n):
            t = k * dt
            for i in range(v):
                recs[i].before_step(k)
                st, fix, out, elapsed = vehicle_step(worlds[i], ctrls[i], t, dt, after[i])
                after[i] = worlds[i].plant.state()
                recs[i].record(k, st, fix, out, after[i], elapsed)
                rows[k, i] = out.separation_rows
            if all(c.lost_at is not None for c in ctrls):
                raise LockstepTimeout(f"lockstep: every controller stopped answering (last: {ctrls[-1].reason})")
        self.record = team_log(team, scs, recs, ctrls, rows)
        return TeamSimStats(
            steps=n, commands=tuple(r.commands for r in remotes),
            rejected_commands=sum(self.inbox.rejections.total(msgs.Channels(i).command) for i in range(v)),
            rejected_telemetry=sum(self.inbox.rejections.total(msgs.Channels(i).telemetry) for i in range(v)),
            lost={team.vehicles[i].name: c.lost_at for i, c in enumerate(ctrls) if c.lost_at is not None})

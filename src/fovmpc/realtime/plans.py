"""A team's plans over the bus (docs/teams.md "Over the bus"): what a controller node of a team knows of its
neighbours' plans, and when it publishes its own.

Every controller node of a team publishes its plan (:attr:`fovmpc.controller.Controller.shared_plan`) on
:data:`~fovmpc.realtime.messages.CHANNEL_PLAN` (:class:`~fovmpc.realtime.fovmpc_lcm.plan_t`, signed) after the
ticks ``k`` with ``k % every == 0`` (``every = max(1, round(1 / (share_rate_hz · T)))``, as
:func:`fovmpc.runs.team.run_team`), and takes its neighbours' with the offline run's rule, in lockstep:

- a plan published after tick ``k'`` (at ``t' = k'·T``) is delivered at tick ``k`` (time ``t``) when ``k' < k``
  and ``t' + latency_s ≤ t`` (the offline run publishes after the whole team has stepped, so no vehicle sees
  another's step early, and delivers at the first step at or after ``t' + latency_s``);
- a delivered plan replaces the newest of its vehicle unless it was made earlier;
- before any plan, each vehicle knows the others' start positions: the simulator publishes them before tick 0
  (``tick = -1``, delivered at once);
- the plan due at tick ``k`` (the newest published after a tick ``k' < k`` that may be delivered) is waited
  for, up to :data:`PLAN_WAIT_S` of wall time (the bus keeps order, so it is normally there before the tick); a
  neighbour whose due plan does not come is *silent* and is not waited for again until one of its plans
  arrives. Its newest plan then ages, and the controller treats it as stale after ``stale_s`` (the conservative
  buffer of :meth:`fovmpc.controller.Controller.step`: held at its last point, ``sigma`` grown up to
  ``stale_sigma_max``).

Plans that fail the checks (:func:`fovmpc.realtime.messages.check_message`: non-finite, a shape, a vehicle id,
a step, a sigma or a position no controller sends; unsigned, forged or replayed: the
:class:`~fovmpc.realtime.messages.Inbox`) are refused and counted per reason, as is a plan naming a vehicle
outside the team (``foreign``; this vehicle's own, which the bus echoes, is ignored); none stops the node.
"""

from __future__ import annotations

import math
from collections import deque

from ..separation import SeparationConfig, SharedPlan
from . import messages as msgs

__all__ = ["PLAN_WAIT_S", "PlanBook", "share_every"]

PLAN_WAIT_S = 0.5
"""s of wall time a lockstep tick waits for a neighbour's due plan before counting the neighbour silent."""
_KEEP = 256  # raw plans kept between two ticks (a flood beyond it is dropped unread and counted)


def share_every(separation: SeparationConfig, period_s: float) -> int:
    """Control ticks between two publications of a plan (``run_team``'s ``every``)."""
    return max(1, int(round(1.0 / (separation.share_rate_hz * period_s))))


class PlanBook:
    """One controller node's view of its neighbours' plans (module docstring).

    Parameters
    ----------
    vehicle : int
        This vehicle's id (its index in the team).
    team_size : int
        Vehicles in the team (ids ``0 … team_size − 1``).
    separation : SeparationConfig
        ``latency_s`` and ``share_rate_hz`` of the delivery rule.
    period_s : float
        s, the control period ``T``.
    inbox : Inbox
        Checks the plans (signature, shape, range) and counts refusals on :data:`~fovmpc.realtime.messages.CHANNEL_PLAN`.
    """

    def __init__(self, vehicle: int, team_size: int, separation: SeparationConfig, period_s: float,
                 inbox: msgs.Inbox) -> None:
        if isinstance(team_size, bool) or not isinstance(team_size, int) or not 1 <= team_size <= msgs.MAX_VEHICLES:
            raise ValueError(f"team_size must be an integer in 1..{msgs.MAX_VEHICLES}, got {team_size!r}")
        if isinstance(vehicle, bool) or not isinstance(vehicle, int) or not 0 <= vehicle < team_size:
            raise ValueError(f"vehicle must be an integer in 0..{team_size - 1}, got {vehicle!r}")
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a positive number of s, got {period_s!r}")
        self.vehicle = vehicle
        self.team_size = team_size
        self.latency_s = separation.latency_s
        self.every = share_every(separation, float(period_s))
        self.period_s = float(period_s)
        self.inbox = inbox
        self._raw: deque[bytes] = deque(maxlen=_KEEP)
        self._pending: list[tuple[int, float, SharedPlan]] = []  # (tick, publish time, plan), in arrival order
        self._latest: list[SharedPlan | None] = [None] * team_size
        self._heard = [-2] * team_size  # the newest publication tick received per vehicle (-2: none)
        self.silent = [False] * team_size
        """Per vehicle: its due plan did not come (not waited for until one of its plans arrives)."""
        self.received = 0
        """Plans taken off the bus (before the checks)."""
        self.accepted = 0
        self.dropped = 0
        """Raw plans dropped unread (more than the buffer holds between two ticks)."""
        self.silent_events = 0
        """Times a neighbour went silent."""

    @property
    def neighbour_ids(self) -> list[int]:
        """The other vehicles' ids, in order."""
        return [j for j in range(self.team_size) if j != self.vehicle]

    def on_plan(self, channel: str, data: bytes) -> None:
        """LCM callback: keep the raw bytes (checked at the next tick; bounded work whatever arrives)."""
        self.received += 1
        if self.inbox.plausible(channel, data):
            if len(self._raw) == self._raw.maxlen:
                self.dropped += 1
            self._raw.append(data)

    def drain(self) -> None:
        """Check the plans that arrived; keep the acceptable ones for delivery."""
        while self._raw:
            m = self.inbox.receive(msgs.CHANNEL_PLAN, self._raw.popleft())
            if m is None:
                continue
            j = int(m.vehicle)
            if j == self.vehicle:  # its own, echoed by the bus
                continue
            if j >= self.team_size:
                self.inbox.rejections.add(msgs.CHANNEL_PLAN, "foreign")
                continue
            try:
                plan = msgs.plan_from_lcm(m)
            except ValueError:  # unreachable after check_message; refused, never raised
                self.inbox.rejections.add(msgs.CHANNEL_PLAN, "range")
                continue
            self.accepted += 1
            self._pending.append((int(m.tick), float(m.publish_time), plan))
            self._heard[j] = max(self._heard[j], int(m.tick))
            self.silent[j] = False

    def due_tick(self, k: int, t: float) -> int:
        """The publication tick of the newest plan a neighbour has delivered at tick ``k`` (time ``t`` s): the
        largest ``k' < k``, a multiple of ``every``, with ``k'·T + latency_s ≤ t``; -1 (the start position)."""
        m = ((k - 1) // self.every) * self.every
        while m >= 0 and m * self.period_s + self.latency_s > t + 1e-9:
            m -= self.every
        return m if m >= 0 else -1

    def missing(self, k: int, t: float) -> list[int]:
        """Neighbours (not silent) whose plan due at tick ``k`` has not arrived."""
        due = self.due_tick(k, t)
        return [j for j in self.neighbour_ids if not self.silent[j] and self._heard[j] < due]

    def mark_silent(self, ids: list[int]) -> None:
        """Stop waiting for these neighbours (until one of their plans arrives)."""
        for j in ids:
            if not self.silent[j]:
                self.silent[j] = True
                self.silent_events += 1

    def neighbours(self, k: int, t: float) -> list[SharedPlan]:
        """Deliver what is due at tick ``k`` (time ``t`` s); the newest plan of every neighbour known, in id
        order (the neighbours never heard of are left out)."""
        keep = []
        for item in self._pending:
            tick, pub, plan = item
            if tick < 0 or (tick < k and pub + self.latency_s <= t + 1e-9):
                old = self._latest[plan.vehicle]
                if old is None or plan.time >= old.time:
                    self._latest[plan.vehicle] = plan
            else:
                keep.append(item)
        self._pending = keep
        return [p for j in self.neighbour_ids if (p := self._latest[j]) is not None]

    def shares(self, k: int) -> bool:
        """Whether this node publishes its plan after tick ``k``."""
        return k % self.every == 0

"""``fovmpc hil`` of a team scenario (docs/teams.md "Over the bus"): one controller node per vehicle and the
team's lockstep simulator (:mod:`fovmpc.realtime.team_sim`) as separate processes over LCM.

One run (``--clock lockstep``):

1. the broker and this process's recorder start as for one vehicle (:class:`~fovmpc.realtime.hil.HilSession`:
   127.0.0.1, signed with a fresh key, every channel recorded to ``DIR/hil.lcmlog``);
2. one controller node per vehicle (``python -m fovmpc node controller --config TEAM --vehicle I --clock
   lockstep``), each on vehicle ``I``'s channels (``FOVMPC_TICK.I`` …) and the team's ``FOVMPC_PLAN``; the run
   waits until every one has announced itself (``FOVMPC_CONFIG.I``);
3. the team's simulator (``python -m fovmpc node sim --scenario TEAM --clock lockstep --record DIR``) flies the
   team's steps and writes each vehicle's record ``DIR/<name>.npz``;
4. ``kill`` (``--kill-controller NAME@S``): the named vehicle's controller node is killed (SIGKILL of its process
   group, by its PID) once the simulated time reaches ``S`` s: the simulator flies that vehicle on its failsafe,
   the others hold it with the conservative buffer;
5. the nodes are stopped by PID (SIGINT, then SIGTERM and SIGKILL of their process groups) and ``DIR/summary.json``
   is written: ``fovmpc run``'s team summary (:meth:`fovmpc.runs.team.TeamLog.summary`) plus ``realtime`` (the
   clock, wall time, real-time factor, exit statuses, what was killed and lost, what this process refused on the
   bus), atomically.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from ..io import atomic_write_json, mark_incomplete
from ..runs.scenario import TeamScenario, load_scenario
from . import messages as msgs
from .hil import LOG_NAME, SUMMARY_NAME, HilError, HilSession, last_line
from .lockstep import LOCKSTEP_EPOCH_US, peek_utime
from .procs import Child, spawn
from .settings import read_text
from .transport import LOOPBACK

__all__ = ["SIM_SUMMARY", "run_team_hil"]

SIM_SUMMARY = "sim_summary.json"
"""The team simulator's summary (read, extended and replaced by ``summary.json``)."""


def run_team_hil(scenario: str | os.PathLike[str], out_dir: str | os.PathLike[str], duration_s: float | None = None,
                 seed: int | None = None, signing: bool = True, key: bytes | None = None, broker: str = "python",
                 listen: str = LOOPBACK, lockstep_timeout_s: float = 10.0, ready_timeout_s: float = 180.0,
                 kill: dict[str, float] | None = None, python: str = sys.executable,
                 port: int | None = None) -> dict[str, Any]:
    """One team HIL run in lockstep (module docstring); returns the summary (also ``DIR/summary.json``).

    Parameters
    ----------
    scenario : path
        A team scenario file (``[[vehicles]]``).
    out_dir : path
    duration_s : float, optional
        s of simulated time (default: the scenario's duration).
    seed : int, optional
        Overrides the team's seed.
    signing, key, broker, listen
        See :class:`~fovmpc.realtime.hil.HilSession`.
    lockstep_timeout_s : float
        s of wall time a tick waits for a vehicle's answer before that vehicle is lost.
    ready_timeout_s : float
        s to wait for every controller node to announce itself.
    kill : dict, optional
        ``{vehicle name: simulated s}``: kill that vehicle's controller node then.
    python : str
        Interpreter of the nodes.
    port : int, optional
        The broker's port (default: a free one).

    Raises
    ------
    HilError
        A node did not come up, the simulator failed (one line with its reason).
    ValueError
        Not a team file, an unknown vehicle in ``kill``, a bad duration.
    """
    source = Path(scenario)
    read_text(source)
    team = load_scenario(source)
    if not isinstance(team, TeamScenario):
        raise ValueError(f"--scenario: {source} is not a team scenario (no [[vehicles]])")
    if duration_s is not None:
        if not duration_s > 0:
            raise ValueError(f"--duration must be positive, got {duration_s!r}")
        try:
            team = team.with_duration(float(duration_s))
        except ValueError as exc:
            raise ValueError(f"--duration: {exc}") from None
    names = [v.name for v in team.vehicles]
    kill = dict(kill or {})
    for name, at in kill.items():
        if name not in names:
            raise ValueError(f"--kill-controller: no vehicle {name!r} in {team.name!r} ({', '.join(names)})")
        if not (isinstance(at, (int, float)) and 0.0 <= at < team.base.duration):
            raise ValueError(f"--kill-controller {name}@{at!r}: the time must be in [0, {team.base.duration:g}) s")
    out = Path(out_dir)
    started = time.monotonic()
    session = HilSession(out, port=port, scenario=source, signing=signing, key=key, broker=broker, listen=listen,
                         clock="lockstep", python=python)
    configs = {msgs.Channels(i).config: i for i in range(len(names))}
    seen: set[int] = set()
    sim_now = [-1.0]
    first_tick: list[float] = []
    controllers: list[Child | None] = [None] * len(names)
    killed: dict[str, float] = {}
    dead: list[tuple[str, Child]] = []
    statuses: dict[str, int | None] = {}

    def watch(channel: str, data: bytes) -> None:
        if channel in configs:
            seen.add(configs[channel])
        elif channel.startswith(msgs.CHANNEL_TICK):
            u = peek_utime(data)
            if u is not None:
                if not first_tick:
                    first_tick.append(time.monotonic())
                sim_now[0] = max(sim_now[0], (u - LOCKSTEP_EPOCH_US) * 1e-6)
                for name, at in kill.items():
                    i = names.index(name)
                    child = controllers[i]
                    if name not in killed and child is not None and sim_now[0] >= at:
                        child.kill()  # SIGKILL of its process group (its PID's): a crash
                        dead.append((name, child))
                        controllers[i] = None
                        killed[name] = sim_now[0]

    session.on_message = watch
    sim: Child | None = None
    sim_status: int | None = None
    with session as s:
        mark_incomplete(out / SUMMARY_NAME)
        env = s.node_env()
        try:
            for i, name in enumerate(names):
                argv = [python, "-m", "fovmpc", "node", "controller", "--lcm", s.url, "--config",
                        str(s.scenario_path), "--clock", "lockstep", "--vehicle", str(i)]
                controllers[i] = spawn(argv, log_path=out / f"controller_{name}.log", env=env,
                                       name=f"controller {name}")
            deadline = time.monotonic() + ready_timeout_s
            while len(seen) < len(names):
                if time.monotonic() > deadline:
                    missing = [names[i] for i in range(len(names)) if i not in seen]
                    raise HilError(f"timed out after {ready_timeout_s:g} s waiting for the controller nodes of "
                                   f"{', '.join(missing)}")
                _check(controllers, names, out)
                s.pump_for(0.05)
            argv = [python, "-m", "fovmpc", "node", "sim", "--lcm", s.url, "--scenario", str(s.scenario_path),
                    "--clock", "lockstep", "--record", str(out), "--timeout", f"{lockstep_timeout_s:g}",
                    "--duration", f"{team.base.duration!r}"]
            if seed is not None:
                argv += ["--seed", str(int(seed))]
            sim = spawn(argv, log_path=out / "sim.log", env=env, name="sim")
            limit = 60.0 + 20.0 * team.base.duration * len(names) + lockstep_timeout_s * len(names)
            if not s.pump_for(limit, lambda: sim is not None and sim.poll() is not None):
                raise HilError(f"timed out after {limit:g} s waiting for the team simulator to finish")
            sim_status = sim.poll()
            if sim_status != 0:
                raise HilError(f"the sim node exited with status {sim_status}: {last_line(out / 'sim.log')}")
        finally:
            for i, name in enumerate(names):
                child, controllers[i] = controllers[i], None
                if child is not None:
                    statuses[name] = child.stop()
            for name, child in dead:
                statuses[name] = child.stop()  # reaped already: closes its log
            if sim is not None:
                status = sim.stop()
                sim_status = status if sim_status is None else sim_status
    wall = time.monotonic() - (first_tick[0] if first_tick else started)
    sim_path = out / SIM_SUMMARY
    summary = json.loads(sim_path.read_text(encoding="utf-8"))
    lost = summary.pop("lost", {})
    summary["realtime"] = {
        "clock": "lockstep",
        "log": str((out / LOG_NAME).resolve()),
        "scenario_file": str(source),
        "duration_s": team.base.duration,
        "wall_time_s": time.monotonic() - started,
        "real_time_factor": team.steps * team.control_period / wall if wall > 0 else None,
        "signing": s.key is not None,
        "broker": {"kind": broker, "listen": listen if broker == "python" else "0.0.0.0"},
        "controller_exit_status": {n: statuses.get(n) for n in names},
        "sim_exit_status": sim_status,
        "killed": killed,
        "lost": lost,
        "rejected": {"hil": s.inbox.rejections.as_dict()},
    }
    atomic_write_json(out / SUMMARY_NAME, summary, sort_keys=True)
    sim_path.unlink()
    return summary


def _check(controllers: list[Child | None], names: list[str], out: Path) -> None:
    """A controller node that exited before the simulator started: one line with its reason."""
    for child, name in zip(controllers, names):
        if child is not None and child.poll() is not None:
            raise HilError(f"the controller node of {name} exited with status {child.poll()}: "
                           f"{last_line(out / f'controller_{name}.log')}")

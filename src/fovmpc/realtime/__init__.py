"""LCM middleware: message types, the controller and simulator nodes, hardware-in-the-loop runs and
replays.

Transports are explicit and local (:mod:`fovmpc.realtime.transport`): ``memq://`` in-process,
``file://`` logs, ``tcpq://127.0.0.1:PORT`` between processes through LCM's TCP service. UDP multicast is
never used. Time stamps are µs of the host's monotonic clock (:mod:`fovmpc.realtime.messages`).
"""

from ..lazy import lazy_exports

#: The public face: the hil entry, the two nodes, the replay, and the messages on the bus (the LCM types of
#: :mod:`~fovmpc.realtime.fovmpc_lcm` and their channels). Imported on first use, so that importing one
#: module of the package (the messages, say) does not load the others.
_EXPORTS = {
    "run_hil": ".hil",
    "HilSession": ".hil",
    "HilError": ".hil",
    "ControllerNode": ".controller_node",
    "ControllerNodeStats": ".controller_node",
    "SimNode": ".sim_node",
    "SimNodeStats": ".sim_node",
    "run_team_hil": ".team_hil",
    "TeamSimNode": ".team_sim",
    "Channels": ".messages",
    "plan_t": ".fovmpc_lcm",
    "replay": ".replay",
    "ReplayResult": ".replay",
    "CommandInfo": ".messages",
    "CHANNEL_TYPES": ".messages",
    "position_fix_t": ".fovmpc_lcm",
    "imu_t": ".fovmpc_lcm",
    "robot_state_t": ".fovmpc_lcm",
    "attitude_command_t": ".fovmpc_lcm",
    "controller_config_t": ".fovmpc_lcm",
    "controller_telemetry_t": ".fovmpc_lcm",
    "sim_truth_t": ".fovmpc_lcm",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = sorted(_EXPORTS)

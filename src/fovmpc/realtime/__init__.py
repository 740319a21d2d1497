"""LCM middleware: message types, the controller and simulator nodes, hardware-in-the-loop runs and
replays.

Transports are explicit and local (:mod:`fovmpc.realtime.transport`): ``memq://`` in-process,
``file://`` logs, ``tcpq://127.0.0.1:PORT`` between processes through LCM's TCP service. UDP multicast is
never used. Time stamps are µs of the host's monotonic clock (:mod:`fovmpc.realtime.messages`).
"""

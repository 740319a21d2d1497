"""A flood of valid fixes on a real-time ``fovmpc hil`` run: command latency and missed ticks (docs/lcm.md).

``python benchmarks/flood.py [--rate 20000] [--flood-s 2] [--duration 6] [--scenario FILE] [--out DIR]``

Runs ``fovmpc hil``'s session (loopback broker, controller and simulator nodes, signed bus) on the linear plant
(it keeps pace on a loaded machine), and from ``--start`` s after the first command publishes ``--rate`` fixes per
second for ``--flood-s`` s from a third process that holds the bus key: valid, signed fixes at the vehicle's
latest position, stamped now (a sensor gone mad, not an attacker). Prints one JSON object: the controller's
command latency (fix time stamp → command, ms) p50/p99/max during the flood and outside it, the ticks and
deadline misses during the flood, the fixes sent, what the broker dropped and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def flooder(url: str, rate: float, seconds: float) -> int:
    """Publish ``rate`` signed fixes per second for ``seconds`` s at the newest genuine fix's position."""
    from fovmpc.realtime import messages as msgs
    from fovmpc.realtime.signing import Signer, key_from_env
    from fovmpc.sensors.base import PositionFix
    from fovmpc.realtime.transport import Bus

    key = key_from_env()
    bus = Bus(url)
    latest = [np.array([0.0, 0.0, 17.0])]

    def on_fix(channel: str, data: bytes) -> None:
        try:
            m = msgs.decode(channel, data)
        except msgs.DECODE_ERRORS:
            return
        if m.sender != signer.sender:
            latest[0] = np.array(m.position)

    signer = Signer(key, (os.getpid() + 7) & 0x7FFFFFFF or 1) if key is not None else None
    sub = bus.subscribe(msgs.CHANNEL_POSITION, on_fix)
    end = time.monotonic() + 30.0
    while time.monotonic() < end and bus.pump(0.05) == 0:
        pass  # wait for the first genuine fix
    bus.lc.unsubscribe(sub)  # its own flood is not its business
    # signed in advance, stamped with the instant each goes out (Python signs about 50k messages a second: too
    # slow to sign 20k a second on a loaded machine while also publishing them)
    n = int(rate * seconds)
    t0_us = msgs.monotonic_utime() + int(0.5e6 + n * 25)
    frames = []
    for i in range(n):
        m = msgs.fix_to_lcm(PositionFix(0.0, latest[0]))
        m.utime = t0_us + int(i * 1e6 / rate)
        frames.append((m.utime, m.encode() if signer is None else signer.sign(msgs.CHANNEL_POSITION, m)))
    sent = stale = i = 0
    try:
        while i < n:
            now = msgs.monotonic_utime()
            while i < n and frames[i][0] <= now:  # what is due now goes out in one burst
                if now - frames[i][0] > 2000:
                    stale += 1  # a sensor does not send a sample it took more than 2 ms ago
                else:
                    bus.publish(msgs.CHANNEL_POSITION, frames[i][1])
                    sent += 1
                i += 1
            time.sleep(0.0003)
    except KeyboardInterrupt:
        pass
    print(json.dumps({"sent": sent, "planned": n, "skipped_late": stale,
                      "seconds": (msgs.monotonic_utime() - t0_us) * 1e-6}), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=20000.0, help="fixes per second (default 20000)")
    p.add_argument("--flood-s", type=float, default=2.0, help="s of flood (default 2)")
    p.add_argument("--start", type=float, default=2.0, help="s after the first command (default 2)")
    p.add_argument("--duration", type=float, default=6.0, help="s of control (default 6)")
    p.add_argument("--scenario", default=None, help="default scenarios/hil_linear.toml")
    p.add_argument("--out", default="out/flood", help="output directory (default out/flood)")
    p.add_argument("--flooders", type=int, default=1, help="processes sharing the rate (default 1)")
    p.add_argument("--flooder", metavar="URL", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.flooder:
        return flooder(args.flooder, args.rate, args.flood_s)

    from fovmpc.realtime.hil import HilSession
    from fovmpc.realtime.logs import read_log
    from fovmpc.realtime.procs import spawn
    from fovmpc.runs.scenario import SCENARIO_DIR

    scenario = Path(args.scenario) if args.scenario else SCENARIO_DIR / "hil_linear.toml"
    out = Path(args.out)
    with HilSession(out, scenario=scenario) as s:
        s.start_controller()
        s.wait_for(lambda: s.config_seen > 0, 180.0, "the controller node")
        s.start_sim()
        s.wait_for(lambda: s.first_command_at is not None, 60.0, "the first command")
        s.pump_for(args.start)
        floods = [spawn([sys.executable, os.path.abspath(__file__), "--flooder", s.url, "--rate",
                         str(args.rate / args.flooders), "--flood-s", str(args.flood_s)],
                        log_path=out / "flooder.log", env=s.node_env(), name=f"flooder{i}")
                  for i in range(args.flooders)]
        s.pump_for(120.0, lambda: all(f.poll() is not None for f in floods))  # they sign first, then flood
        s.pump_for(1.0)
        for f in floods:
            f.stop()
        load = os.getloadavg()
    rec = read_log(out / "hil.lcmlog")
    sent: dict = {"sent": 0, "planned": 0, "skipped_late": 0}
    for line in (out / "flooder.log").read_text().splitlines():
        if line.startswith("{"):
            for k, v in json.loads(line).items():
                if k in sent:
                    sent[k] += v
    senders: dict[int, list[int]] = {}
    for u, f in rec.fixes.items():
        senders.setdefault(f.sender, []).append(u)
    genuine = {f.sender for t in rec.telemetry for f in [rec.fixes.get(t.fix_utime)] if f is not None}
    genuine = {min(senders, key=lambda k: len(senders[k]))} if len(senders) > 1 else genuine
    flood_fixes = sorted(u for k, us in senders.items() if k not in genuine for u in us)  # the flooders' fixes
    lo = min(flood_fixes) if flood_fixes else 0
    hi = max(flood_fixes) if flood_fixes else 0
    during = [c for c in rec.commands if lo <= c.utime <= hi + 10_000]
    outside = [c for c in rec.commands if not lo <= c.utime <= hi + 10_000]
    tele = [t for t in rec.telemetry if lo <= t.utime <= hi + 10_000]

    def pct(cmds: list, q: float) -> float | None:
        lat = [(c.utime - c.fix_utime) * 1e-3 for c in cmds if c.fix_utime]
        return float(np.percentile(lat, q)) if lat else None

    ticks = sorted(t.tick for t in tele)
    missed = (ticks[-1] - ticks[0] + 1 - len(ticks)) if ticks else None
    result = {
        "rate_hz": args.rate, "flood_s": args.flood_s, "fixes_sent": sent, "fixes_in_log": len(rec.fixes),
        "flood_window_s": (hi - lo) * 1e-6, "ticks_during_flood": len(tele),
        "ticks_skipped_during_flood": missed,
        "deadline_misses_during_flood": (max(t.deadline_misses for t in tele) - min(t.deadline_misses for t in tele))
        if tele else None,
        "latency_ms_during": {"p50": pct(during, 50), "p99": pct(during, 99), "max": pct(during, 100)},
        "latency_ms_outside": {"p50": pct(outside, 50), "p99": pct(outside, 99), "max": pct(outside, 100)},
        "coalesced": max((t.coalesced for t in rec.telemetry), default=0),
        "load_average": load,
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

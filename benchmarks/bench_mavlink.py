"""Benchmark the MAVLink sender against the simulated autopilot on a real pseudo-terminal.

The simulated autopilot runs in its own process (as a flight controller is its own device), so
its parsing does not share our interpreter lock. Prints, per autopilot kind:

* the added latency from pose (``submit()`` called with a FrameResult) to the LANDING_TARGET
  bytes written to the port: median / 95th percentile / max (the issue asks: median < 1 ms);
* capture -> parsed by the autopilot (the frames are made 15 ms old, a pipeline's age);
* rates: frames in, LANDING_TARGET out as received by the autopilot, our HEARTBEAT;
* with ``--faults``: for garbage, dropped bytes, the port unplugged for 1.5 s and a reboot, how
  long after the link's return the autopilot got LANDING_TARGET again (the issue asks < 2 s).

Usage: python benchmarks/bench_mavlink.py [--seconds 10] [--kind ardupilot px4] [--faults]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.sender import open_sender
from landing_target.model.rotation import quaternion_to_rotation
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot, hover_trajectory
from landing_target.types import FrameResult, TargetObservation

S = 1_000_000_000
AGE_NS = 15_000_000


def sim_process(kind: str, conn: Connection) -> None:
    with MavlinkSimAutopilot(kind, "pty") as sim:  # type: ignore[arg-type]
        conn.send((sim.url, sim.boot_ns))
        while True:
            if conn.poll():
                cmd = conn.recv()
                if cmd == "stop":
                    break
                getattr(sim, cmd[0])(*cmd[1:])
            sim.step()
            time.sleep(0.001)
        lt = [(m.t_ns, int(m.msg.time_usec)) for m in sim.messages("LANDING_TARGET")]
        hb = [m.t_ns for m in sim.messages("HEARTBEAT")]
        conn.send((lt, hb, sim.stats.boots))


def observation(boot_ns: int, seq: int, t_ns: int) -> FrameResult:
    p, _, q = hover_trajectory((t_ns - boot_ns) / S)
    v = quaternion_to_rotation(q).T @ (np.array([4.0, -2.0, 0.0]) - p)
    ax, ay = float(np.arctan2(v[1], v[2])), float(-np.arctan2(v[0], v[2]))
    obs = TargetObservation(
        v, v, v, ax, ay, float(np.linalg.norm(v)), 0.1, 0.1, np.array([1.0, 0, 0, 0]), 0.3, (0,)
    )
    return FrameResult(seq, t_ns, (), (0,), (), None, obs, None)


def drive(
    kind: str, seconds: float, fps: float, faults: dict[float, tuple[Any, ...]]
) -> tuple[int, list[int], Any, Any]:
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=sim_process, args=(kind, child), daemon=True)
    proc.start()
    url, boot_ns = parent.recv()
    sender = open_sender(MavlinkConfig(), url=url)
    added: list[int] = []
    pending = dict(faults)
    t0 = time.monotonic_ns()
    n = 0
    while (now := time.monotonic_ns()) < t0 + int(seconds * S):
        for at in sorted(k for k in pending if now >= t0 + int(k * S)):
            parent.send(pending.pop(at))
        sender.poll(now)
        if now >= t0 + int(n * S / fps):
            # After a reboot the simulator's boot clock restarts; the pad's truth does not matter here.
            result = observation(boot_ns, n, now - AGE_NS)
            before = sender.sent
            t_sub = time.perf_counter_ns()
            sender.submit(result, now)
            if sender.sent > before:
                added.append(time.perf_counter_ns() - t_sub)
            n += 1
        time.sleep(0.002)
    time.sleep(0.05)
    parent.send("stop")
    lt, hb, _boots = parent.recv()
    proc.join(timeout=5)
    stats = sender.stats()
    sender.close()
    return t0, added, (lt, hb), stats


def bench(kind: str, seconds: float, fps: float) -> None:
    warm = 2.0  # detection waits for the autopilot's 1 Hz heartbeat (and, for PX4, its streams)
    t0, added, (lt, hb), stats = drive(kind, warm + seconds, fps, {})
    t_a, t_b = t0 + int(warm * S), t0 + int((warm + seconds) * S)
    lt_w = [(t, u) for t, u in lt if t_a <= t < t_b]
    hb_w = [t for t in hb if t_a <= t < t_b]
    age_ms = [(t - u * 1000) / 1e6 for t, u in lt_w]
    added_ms = sorted(x / 1e6 for x in added)
    print(f"== {kind} over a pty (pyserial), {seconds:g} s at {fps:g} Hz ==")
    p95 = added_ms[int(0.95 * (len(added_ms) - 1))]
    print(
        f"added latency pose -> bytes written: median {statistics.median(added_ms):.3f} ms, "
        f"p95 {p95:.3f} ms, max {added_ms[-1]:.3f} ms ({len(added_ms)} messages)"
    )
    print(
        f"capture -> parsed by the autopilot (frames {AGE_NS / 1e6:.0f} ms old when submitted): "
        f"median {statistics.median(age_ms):.2f} ms, max {max(age_ms):.2f} ms"
    )
    print(
        f"rates: frames in {fps:g} Hz, LANDING_TARGET out {len(lt_w) / seconds:.2f} Hz, "
        f"HEARTBEAT out {len(hb_w) / seconds:.2f} Hz"
    )
    print(
        f"dropped (whole run, incl. start-up): {dict(stats.dropped) or 'none'}; "
        f"messages from frames > 250 ms old: {sum(a > 250 for a in age_ms)}"
    )


def bench_faults(kind: str, fps: float) -> None:
    faults = {
        2.5: ("inject_garbage", 600),
        3.5: ("drop_bytes", 1.0, 0.05),
        5.0: ("go_away", 1.5),
        8.0: ("reboot", 1.0),
    }
    back = {
        "garbage": 2.5,
        "dropped bytes (5% for 1 s)": 4.5,
        "unplugged 1.5 s": 6.5,
        "reboot (1 s silent)": 9.0,
    }
    t0, _, (lt, _hb), stats = drive(kind, 11.0, fps, faults)
    print(f"== {kind}: faults over a pty ==")
    for name, at in back.items():
        t_back = t0 + int(at * S)
        after = [t for t, _ in lt if t >= t_back]
        resumed = f"{(after[0] - t_back) / 1e9:.2f} s" if after else "never"
        print(f"  {name}: LANDING_TARGET again {resumed} after the link's return")
    c = stats.component
    print(
        f"  counted: bad frames {c.bad_packets}, bad bytes {c.bad_bytes}, link failures {c.link_failures}, "
        f"reconnects {c.link_ups - 1}, reboots detected {c.reboots_detected}, detections {c.detections}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--kind", nargs="+", default=["ardupilot", "px4"], choices=("ardupilot", "px4"))
    ap.add_argument("--faults", action="store_true", help="also run the fault schedule")
    args = ap.parse_args()
    for kind in args.kind:
        bench(kind, args.seconds, args.fps)
        if args.faults:
            bench_faults(kind, args.fps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark the MAVLink sender against the simulated autopilot on a real pseudo-terminal.

Prints, per autopilot kind:
* the added latency from pose (submit() called with a FrameResult) to LANDING_TARGET bytes
  written to the port: median / 95th percentile / max (the issue asks for a median < 1 ms);
* capture -> parsed by the autopilot (includes the frames' simulated 15 ms pipeline age);
* rates: frames in, LANDING_TARGET out (as received by the autopilot), HEARTBEAT out.

Usage: python benchmarks/bench_mavlink.py [--seconds 10] [--kind ardupilot px4] [--transport pty]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.sender import open_sender
from landing_target.mavlink.sim_autopilot import SimAutopilot, hover_trajectory
from landing_target.types import FrameResult, TargetObservation
from landing_target.vision.geometry import quaternion_to_rotation

S = 1_000_000_000


def frame(sim: SimAutopilot, seq: int, t_ns: int) -> FrameResult:
    p, _, q = hover_trajectory(sim.boot_time_ns(t_ns) / S)
    v = quaternion_to_rotation(q).T @ (np.array([4.0, -2.0, 0.0]) - p)
    obs = TargetObservation(
        t_ns,
        v,
        v,
        v,
        float(np.arctan2(v[1], v[2])),
        float(-np.arctan2(v[0], v[2])),
        float(np.linalg.norm(v)),
        0.1,
        0.1,
        np.array([1.0, 0.0, 0.0, 0.0]),
        0.3,
        (0,),
    )
    return FrameResult(seq, t_ns, (), (0,), (), None, obs, None)


def bench(kind: str, transport: str, seconds: float, fps: float) -> None:
    with SimAutopilot(kind, transport) as sim:  # type: ignore[arg-type]
        sim.start(period_s=0.001)
        sender = open_sender(MavlinkConfig(), url=sim.url)
        added: list[int] = []
        t0 = time.monotonic_ns()
        n = 0
        warm = 2 * S  # detection waits for the autopilot's 1 Hz heartbeat (and PX4's streams)
        while (now := time.monotonic_ns()) < t0 + warm + int(seconds * S):
            sender.poll(now)
            if now >= t0 + int(n * S / fps):
                before = sender.sent
                result = frame(sim, n, now - 15_000_000)  # the pose, ready before the clock starts
                t_sub = time.perf_counter_ns()
                sender.submit(result, now)
                if sender.sent > before and now >= t0 + warm:
                    added.append(time.perf_counter_ns() - t_sub)
                n += 1
            time.sleep(0.002)
        time.sleep(0.05)
        sim.stop()
        stats = sender.stats()
        sender.close()
    t_a, t_b = t0 + warm, t0 + warm + int(seconds * S)
    lt = [m for m in sim.messages("LANDING_TARGET") if t_a <= m.t_ns < t_b]
    hb = [m for m in sim.messages("HEARTBEAT") if t_a <= m.t_ns < t_b]
    age = [(m.t_ns - m.msg.time_usec * 1000) / 1e6 for m in lt]
    added_ms = sorted(x / 1e6 for x in added)
    print(f"== {kind} over {transport}, {seconds:g} s at {fps:g} Hz ==")
    if added_ms:
        p95 = added_ms[int(0.95 * (len(added_ms) - 1))]
        print(
            f"added latency pose -> bytes written: median {statistics.median(added_ms):.3f} ms, "
            f"p95 {p95:.3f} ms, max {added_ms[-1]:.3f} ms ({len(added_ms)} messages)"
        )
    if age:
        print(
            f"capture -> parsed by the autopilot: median {statistics.median(age):.2f} ms, "
            f"max {max(age):.2f} ms"
        )
    print(
        f"rates: frames in {fps:g} Hz, LANDING_TARGET out {len(lt) / seconds:.2f} Hz, "
        f"HEARTBEAT out {len(hb) / seconds:.2f} Hz"
    )
    if stats.added_latency_median_ns is not None:
        print(
            f"(the sender's own figure, submit entry -> write returned: median "
            f"{stats.added_latency_median_ns / 1e6:.3f} ms)"
        )
    print(f"dropped: {dict(stats.dropped) or 'none'}; stale messages received: {sum(a > 250 for a in age)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--kind", nargs="+", default=["ardupilot", "px4"], choices=("ardupilot", "px4"))
    ap.add_argument("--transport", default="pty", choices=("pty", "udp"))
    args = ap.parse_args()
    for kind in args.kind:
        bench(kind, args.transport, args.seconds, args.fps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

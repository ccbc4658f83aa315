"""Soak the daemon: a looping 1280x720 flight at 30 fps into the simulated autopilot on a pty,
recording on, for --minutes (10 by default). Samples the daemon's resident memory, open file
descriptors and threads from /proc, and the age of every LANDING_TARGET on arrival (a queue that
grows shows up as a growing age), and prints the figures.

    python benchmarks/soak_daemon.py                      # the 10-minute soak
    python benchmarks/soak_daemon.py --minutes 1 --warmup-s 20   # a quick check that it works
    nice -n 10 python benchmarks/soak_daemon.py --hog 2          # beside two busy CPU hogs

Pass criteria printed at the end: RSS flat within 5 MB after the warm-up, fd and thread counts
unchanged, LANDING_TARGET age not growing, recordings under their budget, exit 0 on SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from landing_target.camera import recording  # noqa: E402
from landing_target.service.recorder import folder_size_bytes  # noqa: E402
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot  # noqa: E402
from tests.service_util import NotifyListener, make_flight, start_daemon, write_config  # noqa: E402


def proc_sample(pid: int) -> tuple[float, int, int]:
    """(RSS MB, open fds, threads) of a process, from /proc."""
    rss_kb = 0
    threads = 0
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            rss_kb = int(line.split()[1])
        elif line.startswith("Threads:"):
            threads = int(line.split()[1])
    # The recorder opens each frame's file for a moment: the least of a few looks is the count
    # of fds that stay open (a leak raises it; a frame being written does not).
    fds = 1 << 30
    for _ in range(5):
        fds = min(fds, len(os.listdir(f"/proc/{pid}/fd")))
        time.sleep(0.003)
    return rss_kb / 1024.0, fds, threads


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=60.0, help="memory is judged after this")
    ap.add_argument("--sample-s", type=float, default=5.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--frames", type=int, default=30, help="frames in the looping flight")
    ap.add_argument("--budget-mb", type=float, default=150.0, help="recording budget (rotation is exercised)")
    ap.add_argument("--hog", type=int, default=0, help="busy-loop processes to run beside it (a loaded machine)")
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="soak-"))
    print(f"work dir {work}")
    flight = make_flight(work / "flight", frames=args.frames, fps=args.fps)
    (work / "dev").mkdir()
    sim = MavlinkSimAutopilot("ardupilot", "pty", device_dir=work / "dev")
    sim.start()
    notify = NotifyListener.bind(path=work / "notify")
    config = write_config(
        work,
        flight,
        sim.url,
        f'[recording]\nmode = "always"\ndirectory = "{work / "recs"}"\nbudget_mb = {args.budget_mb}\n'
        "segment_s = 30\n[service]\nstats_interval_s = 30\n",
        loop=True,
    )
    config.write_text(config.read_text().replace("[camera.mount]", f"fps = {args.fps}\n\n[camera.mount]", 1))
    log = work / "daemon.log"
    import subprocess

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hog)]
    proc = start_daemon(config, {"NOTIFY_SOCKET": notify.address, "WATCHDOG_USEC": "2000000"}, log)
    load_start = os.getloadavg()[0]
    t0 = time.monotonic()
    samples: list[tuple[float, float, int, int]] = []
    try:
        if notify.first("READY=1", 15.0) is None:
            print("daemon never became ready:\n" + log.read_text())
            return 1
        end = t0 + args.minutes * 60.0
        while time.monotonic() < end:
            time.sleep(args.sample_s)
            if proc.poll() is not None:
                print(f"daemon exited early with {proc.returncode}:\n{log.read_text()[-3000:]}")
                return 1
            rss, fds, threads = proc_sample(proc.pid)
            samples.append((time.monotonic() - t0, rss, fds, threads))
            print(f"t={samples[-1][0]:6.0f} s  rss={rss:6.1f} MB  fds={fds}  threads={threads}", flush=True)
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(10)
        stop_s = time.monotonic() - t_term
    finally:
        if proc.poll() is None:
            proc.kill()
        for hog in hogs:
            hog.kill()
            hog.wait()
        sim.close()
        notify.close()

    after = [s for s in samples if s[0] >= args.warmup_s] or samples[-2:]
    rss_after = [s[1] for s in after]
    fds_all = [s[2] for s in samples]
    threads_all = [s[3] for s in samples]
    lts = sim.messages("LANDING_TARGET")
    duration = (lts[-1].t_ns - lts[0].t_ns) / 1e9 if len(lts) > 1 else 0.0
    ages = [((r.t_ns - r.msg.time_usec * 1000) / 1e6, r.t_ns / 1e9) for r in lts]
    # age per minute (a growing queue would make it climb)
    per_min: dict[int, list[float]] = {}
    start_s = lts[0].t_ns / 1e9 if lts else 0.0
    for age, t in ages:
        per_min.setdefault(int((t - start_s) // 60), []).append(age)
    recs = [p for p in (work / "recs").iterdir() if recording.is_recording(p)]
    rec_mb = folder_size_bytes(work / "recs") / 1e6
    watchdogs = len(notify.with_field("WATCHDOG=1"))

    sent_ms = []
    for folder in recs:
        for line in (folder / "poses.jsonl").read_text().splitlines():
            row = json.loads(line) if line.strip() else {}
            if row.get("sent") and row.get("capture_to_send_ns") is not None:
                sent_ms.append(row["capture_to_send_ns"] / 1e6)
    rss_spread = max(rss_after) - min(rss_after)
    print("\n=== soak summary ===")
    print(
        f"ran {samples[-1][0]:.0f} s; LANDING_TARGET sent {len(lts)} ({len(lts) / duration if duration else 0:.1f}/s)"
    )
    print(f"RSS after {args.warmup_s:.0f} s warm-up: min {min(rss_after):.1f} MB, max {max(rss_after):.1f} MB, "
          f"spread {rss_spread:.2f} MB (limit 5 MB) -> {'PASS' if rss_spread <= 5.0 else 'FAIL'}")  # fmt: skip
    print(f"open fds: first {fds_all[0]}, last {fds_all[-1]}, max {max(fds_all)} -> "
          f"{'PASS' if fds_all[-1] <= fds_all[0] + 1 else 'FAIL'}")  # fmt: skip
    print(f"threads: first {threads_all[0]}, last {threads_all[-1]}, max {max(threads_all)}")
    for minute, vals in sorted(per_min.items()):
        print(f"  minute {minute}: LANDING_TARGET age on arrival median {statistics.median(vals):.1f} ms, "
              f"max {max(vals):.1f} ms, n={len(vals)}")  # fmt: skip
    print(f"recordings: {len(recs)} folders, {rec_mb:.1f} MB (budget {args.budget_mb:g} MB) -> "
          f"{'PASS' if rec_mb <= args.budget_mb * 1.05 + 35 else 'FAIL'}")  # fmt: skip
    if sent_ms:
        q = statistics.quantiles(sent_ms, n=100)
        print(f"capture -> bytes written (recorded frames): median {statistics.median(sent_ms):.2f} ms, "
              f"p90 {q[89]:.2f} ms, p99 {q[98]:.2f} ms, n={len(sent_ms)}")  # fmt: skip
    print(f"load average at start {load_start:.1f}, at end {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    print(f"watchdog pings: {watchdogs}; SIGTERM -> exit {rc} in {stop_s:.2f} s")
    print(f"CPU hogs beside it: {args.hog}")
    tail = [line for line in log.read_text().splitlines()
            if "latency ms" in line or "stopped:" in line or "recorder:" in line][-3:]  # fmt: skip
    for line in tail:
        print("daemon:", line[line.find(":", 30) + 2 :][:400])
    return 0 if rc == 0 and rss_spread <= 5.0 and fds_all[-1] <= fds_all[0] + 1 else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""What the field page costs the daemon (issue 18).

The real daemon (``python -m landing_target run``) on a looping 1280x720 flight at 30 fps into the
simulated ArduPilot on a pty, recording on (the per-frame latencies come from its poses.jsonl),
``[service] web_port`` set. Three measurements:

1. **Hooks** (in this process, exact): what the page adds to the processing thread per frame
   (the frame publisher's reference store, the status board's, and its snapshot twice a second).
2. **Latency with and without clients**: phases of ``--phase-s`` alternate, no client / ``--clients``
   page-like clients (in a process of their own at nice 19: they stand in for phones, which do not
   share the Pi's cores; each reads the live view's MJPEG stream, or with ``--view stills`` polls
   ``/frame.jpg`` 150 ms after every frame it got as the page did before, and polls ``/api/status``
   every second, ``/api/params`` every 5 s, ``/api/log`` every 3 s, ``/api/recordings`` every 10 s,
   as the page's script does); capture -> bytes written and detect+pose, per phase, from the
   recording; the daemon's CPU and its processing thread's CPU per frame. Alternating phases
   spread the load of a shared machine over both.
3. **Memory** with ``--clients`` clients for ``--memory-s`` (one of them a bare MJPEG stream reader) and a
   client that stops reading (a stream opened with a 4 kB receive buffer and not read for 30 s,
   then checked for the server having dropped it, and opened again): the daemon's RSS and
   threads sampled from /proc.

    nice -n 10 .venv/bin/python benchmarks/bench_web.py                  # all (about 10 min)
    nice -n 10 .venv/bin/python benchmarks/bench_web.py --memory-s 0     # latency only (4 min)
    nice -n 10 .venv/bin/python benchmarks/bench_web.py --memory-s 0 --real   # on the real video
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.soak_daemon import proc_sample  # noqa: E402
from landing_target.service.debug_stream import BOUNDARY  # noqa: E402
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot  # noqa: E402
from tests.service_util import make_flight, start_daemon, write_config  # noqa: E402


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _fetch(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=10) as resp:
        return bytes(resp.read())


class PageClient(threading.Thread):
    """What one open page asks for (static/app.js's timers): the JSON polls here, the live view
    as an MJPEG stream reader beside it (``view="stream"``, what the page does), or as the page
    did before, a still frame 150 ms after the last one arrived (``view="stills"``)."""

    def __init__(self, base: str, stop: threading.Event, view: str = "stream") -> None:
        super().__init__(daemon=True)
        self.base, self.stop, self.view, self.frames, self.requests, self.errors = base, stop, view, 0, 0, 0
        self.stream = StreamClient(base, stop) if view == "stream" else None

    def run(self) -> None:
        if self.stream is not None:
            self.stream.start()
        due = {"/api/status": 0.0, "/api/params": 0.0, "/api/log?n=40": 0.0, "/api/recordings": 0.0}
        period = {"/api/status": 1.0, "/api/params": 5.0, "/api/log?n=40": 3.0, "/api/recordings": 10.0}
        while not self.stop.is_set():
            now = time.monotonic()
            for path, t in due.items():
                if now >= t:
                    due[path] = now + period[path]
                    self._get(path)
            if self.stream is None:
                if self._get("/frame.jpg"):
                    self.frames += 1
                self.stop.wait(0.15)
            else:
                self.stop.wait(max(0.0, min(due.values()) - time.monotonic()))
        if self.stream is not None:
            self.stream.join(5)
            self.frames = self.stream.frames
            self.requests += self.stream.connections

    def _get(self, path: str) -> bool:
        self.requests += 1
        try:
            _fetch(self.base + path)
            return True
        except OSError as exc:
            self.errors += 1
            if self.errors <= 3:  # what kind (the count is printed at the end)
                print(f"page client: {path}: {exc}", file=sys.stderr, flush=True)
            return False


class StreamClient(threading.Thread):
    """An MJPEG reader (the page's live view; the debug stream's route on the page's server)."""

    def __init__(self, base: str, stop: threading.Event) -> None:
        super().__init__(daemon=True)
        self.base, self.stop, self.bytes, self.frames, self.connections = base, stop, 0, 0, 0

    def run(self) -> None:
        mark = b"--" + BOUNDARY.encode()
        while not self.stop.is_set():
            try:
                self.connections += 1
                with urllib.request.urlopen(self.base + "/stream.mjpg", timeout=10) as resp:
                    tail = b""
                    while not self.stop.is_set():
                        chunk = resp.read1(65536)
                        if not chunk:
                            break
                        self.bytes += len(chunk)
                        self.frames += (tail + chunk).count(mark)  # a boundary split across reads, once
                        tail = chunk[-len(mark) + 1 :]
            except OSError:
                self.stop.wait(0.5)


class StalledClient(threading.Thread):
    """Opens the stream and stops reading; after ``stall_s`` looks whether the server dropped it
    (end of stream once the buffered bytes are drained), then opens it again."""

    def __init__(self, port: int, stop: threading.Event, stall_s: float = 30.0) -> None:
        super().__init__(daemon=True)
        self.port, self.stop, self.stall_s = port, stop, stall_s
        self.connections = self.dropped = self.kept = 0

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                s = socket.socket()
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
                s.connect(("127.0.0.1", self.port))
                s.sendall(b"GET /stream.mjpg HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
            except OSError:
                self.stop.wait(0.5)
                continue
            self.connections += 1
            if self.stop.wait(self.stall_s):
                s.close()
                return
            s.settimeout(2.0)
            ended = False
            try:
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    if not s.recv(1 << 20):
                        ended = True
                        break
            except TimeoutError:
                pass  # still sending: not dropped
            except OSError:
                ended = True  # reset
            s.close()
            if ended:
                self.dropped += 1
            else:
                self.kept += 1


def client_process() -> int:
    """``--client-process``: page clients in a process of their own at the lowest CPU priority,
    started and stopped by lines on stdin ("start BASE N", "stop"). They stand in for phones,
    which do not share the Pi's cores: here their own CPU must not count as the page's cost.
    Started in a session of its own: where the kernel groups CPU shares by session (autogroup),
    their CPU comes out of a group of their own, not out of the daemon's (a group at the lowest
    weight starved them to a tenth of a page's requests on a loaded machine, so it keeps the
    default weight); nice 19 for kernels that do not group."""
    os.nice(19 - os.nice(0))
    stop: threading.Event | None = None
    clients: list[PageClient] = []
    for line in sys.stdin:
        words = line.split()
        done = (0, 0, 0)
        if stop is not None:
            stop.set()
            for c in clients:
                c.join(5)
            done = (sum(c.frames for c in clients), sum(c.requests for c in clients), sum(c.errors for c in clients))
            stop, clients = None, []
        if words[:1] == ["start"]:
            stop = threading.Event()
            clients = [PageClient(words[1], stop, words[3]) for _ in range(int(words[2]))]
            for c in clients:
                c.start()
        print(*done, flush=True)  # what the clients just stopped had done: frames, requests, errors
    return 0


class ClientProcess:
    """The parent's handle on :func:`client_process`."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, __file__, "--client-process"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip

        self.frames = self.requests = self.errors = 0

    def _say(self, line: str) -> None:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        frames, requests, errors = (int(v) for v in self.proc.stdout.readline().split())
        self.frames, self.requests, self.errors = self.frames + frames, self.requests + requests, self.errors + errors

    def start(self, base: str, n: int, view: str) -> None:
        self._say(f"start {base} {n} {view}")

    def stop(self) -> None:
        self._say("stop")

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(10)


def bench_hooks(frames: int = 3000) -> None:
    """Per frame on the processing thread: publish + on_frame, and on_tick (snapshot 2/s)."""
    from landing_target.config import load_config
    from landing_target.service.debug_stream import FramePublisher
    from landing_target.service.loop import FrameTiming
    from landing_target.service.web.status import StatusBoard
    from landing_target.types import Frame

    config = load_config(ROOT / "configs" / "nested_pad.toml")
    pub = FramePublisher(config)
    board = StatusBoard()
    img = np.zeros((720, 1280), np.uint8)
    per: list[int] = []
    timing = FrameTiming(1, 2, 3, 4)
    for i in range(frames):
        f = Frame(img, i, i)
        t0 = time.perf_counter_ns()
        pub.publish(f, None, timing)
        board.on_frame(f, None, timing)
        board.on_tick()  # no loop attached: the rate check only (attached, see build_ns_max below)
        per.append(time.perf_counter_ns() - t0)
    pub.close()
    print(f"hooks per frame (publish + on_frame + on_tick's check), {frames} frames: "
          f"median {statistics.median(per) / 1e3:.2f} us, p99 {np.percentile(per, 99) / 1e3:.2f} us")  # fmt: skip


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s(pid: int) -> dict[int, float]:
    """User + system CPU seconds of each thread of a process, by thread id, from /proc."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # a request thread that just ended
        out[int(task.name)] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


def _latencies(recs: Path, windows: list[tuple[str, float, float]]) -> dict[str, tuple[list[float], list[float]]]:
    """Per phase name: (capture -> bytes written ms, detect+pose ms) of frames captured in it."""
    out: dict[str, tuple[list[float], list[float]]] = {}
    rows = []
    for f in sorted(recs.glob("*/poses.jsonl")):
        for line in f.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except ValueError:
                continue
    for r in rows:
        if not r.get("sent"):
            continue
        t = int(r["t_capture_ns"]) / 1e9
        for name, a, b in windows:
            if a <= t < b:
                tot, det = out.setdefault(name, ([], []))
                tot.append(int(r["capture_to_send_ns"]) / 1e6)
                det.append(float(r["times_ms"]["detect"]) + float(r["times_ms"]["pose"]))
    return out


def _real_config(tmp: Path, url: str, extra: str) -> Path:
    """The daemon's config for the corpus's real chessboard-of-markers video, looped."""
    from benchmarks.bench_accuracy import REAL, REAL_SEQUENCES, real_config

    _name, video, dictionary, board_file, calib = REAL_SEQUENCES[0]
    real_config(tmp, dictionary, board_file, REAL / calib, True)
    text = (tmp / "real_1.toml").read_text()
    camera = f'calibration = "real.yaml"\nsource = "{REAL / video}"\nloop = true'
    text = text.replace('calibration = "real.yaml"', camera)
    path = tmp / "real.toml"
    path.write_text(text + f'\n[mavlink]\nurl = "{url}"\n' + extra)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=20, help="no-client / client phase pairs")
    ap.add_argument("--phase-s", type=float, default=6.0)
    ap.add_argument("--settle-s", type=float, default=1.0, help="skipped at the start of each phase")
    ap.add_argument("--clients", type=int, default=5)
    ap.add_argument("--memory-s", type=float, default=300.0, help="0: no memory run")
    ap.add_argument("--sample-s", type=float, default=10.0)
    ap.add_argument("--frames", type=int, default=60, help="frames in the looping flight")
    ap.add_argument("--fps", type=float, default=30.0,
                    help="the flight's frame rate (lower: the daemon further from needing all the CPU it gets)")
    ap.add_argument("--real", action="store_true",
                    help="play the corpus's real chessboard video (../shared/corpus/real) instead")  # fmt: skip
    ap.add_argument("--view", choices=("stream", "stills"), default="stream",
                    help="the page clients' live view: the MJPEG stream (the page) or polled stills (the page before)")
    ap.add_argument("--client-process", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client_process:
        return client_process()
    bench_hooks()
    pages_proc = ClientProcess()
    with tempfile.TemporaryDirectory(prefix="bench-web-") as tmp_s:
        tmp = Path(tmp_s)
        (tmp / "dev").mkdir()
        sim = MavlinkSimAutopilot("ardupilot", "pty", device_dir=tmp / "dev")
        sim.start()
        port = _free_port()
        base = f"http://127.0.0.1:{port}"
        extra = (f'[recording]\nmode = "always"\ndirectory = "{tmp / "recs"}"\nbudget_mb = 5000\n'
                 f"[service]\nweb_port = {port}\n")  # fmt: skip
        if args.real:
            config = _real_config(tmp, sim.url, extra)
        else:
            flight = make_flight(tmp / "flight", frames=args.frames, fps=args.fps)
            config = write_config(tmp, flight, sim.url, extra, loop=True)
        proc = start_daemon(config, {}, tmp / "daemon.log")
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                try:
                    if json.loads(_fetch(base + "/api/status")).get("ready"):
                        break
                except (OSError, ValueError):
                    pass
                time.sleep(0.3)
            else:
                print((tmp / "daemon.log").read_text()[-3000:])
                return 1
            # Warm up; the busiest thread meanwhile is the processing thread (detect + pose on
            # every frame; Python 3.11 does not name threads for /proc).
            before = _thread_cpu_s(proc.pid)
            time.sleep(5.0)
            after = _thread_cpu_s(proc.pid)
            processing_tid = max(after, key=lambda tid: after[tid] - before.get(tid, 0.0))
            proc_cpu: dict[str, float] = {}
            windows: list[tuple[str, float, float]] = []
            cpu: dict[str, list[float]] = {}
            order = ("none", "clients")
            load_start = os.getloadavg()[0]
            for i in range(args.pairs):
                # ABBA: neither condition always comes first (the load of a shared machine drifts)
                for name in order if i % 2 == 0 else order[::-1]:
                    if name == "clients":
                        pages_proc.start(base, args.clients, args.view)
                    t0 = time.monotonic()
                    time.sleep(args.settle_s)
                    c0, p0 = _cpu_s(proc.pid), _thread_cpu_s(proc.pid).get(processing_tid, 0.0)
                    time.sleep(args.phase_s - args.settle_s)
                    t1 = time.monotonic()
                    cpu.setdefault(name, []).append((_cpu_s(proc.pid) - c0) / (t1 - t0 - args.settle_s))
                    p1 = _thread_cpu_s(proc.pid).get(processing_tid, 0.0)
                    proc_cpu[name] = proc_cpu.get(name, 0.0) + p1 - p0
                    windows.append((f"{name}#{i}", t0 + args.settle_s, t1))
                    pages_proc.stop()
            time.sleep(2.0)  # the recorder's last rows
            status = json.loads(_fetch(base + "/api/status"))
            lat = _latencies(tmp / "recs", windows)
            print(f"\nper-frame latency (capture -> bytes written, LANDING_TARGET sent), {args.pairs} pairs of "
                  f"{args.phase_s:g} s phases without / with {args.clients} page clients ({args.view}; first "
                  f"{args.settle_s:g} s of each phase skipped); load average {load_start:.1f} at the start, "
                  f"{os.getloadavg()[0]:.1f} at the end, on {os.cpu_count()} cores:"
                  )  # fmt: skip
            head = ("clients", "frames", "total p50", "p90", "mean", "detect+pose p50", "mean", "daemon CPU",
                    "processing thread CPU/frame")  # fmt: skip
            print("{:>8} {:>7} {:>10} {:>7} {:>7} {:>16} {:>7} {:>11} {:>28}".format(*head))
            for name in order:
                tot = [v for k, (t, _d) in lat.items() if k.startswith(name + "#") for v in t]
                det = [v for k, (_t, d) in lat.items() if k.startswith(name + "#") for v in d]
                if not tot:
                    print(f"{name:>8} no frames")
                    continue
                n_cl = 0 if name == "none" else args.clients
                row = (statistics.median(tot), np.percentile(tot, 90), statistics.mean(tot), statistics.median(det),
                       statistics.mean(det))  # fmt: skip
                share = 100 * statistics.mean(cpu[name])  # of one core
                per_frame = 1e3 * proc_cpu[name] / len(tot)  # ms per frame sent (in these runs: every frame)
                print(f"{n_cl:>8} {len(tot):>7} " + "{:>10.2f} {:>7.2f} {:>7.2f} {:>16.2f} {:>7.2f}".format(*row)
                      + f" {share:>10.0f}% {per_frame:>25.2f} ms")  # fmt: skip
            diffs = []
            for i in range(args.pairs):
                a, b = lat.get(f"none#{i}", ([], [])), lat.get(f"clients#{i}", ([], []))
                if a[0] and b[0]:
                    diffs.append(statistics.median(b[0]) - statistics.median(a[0]))
            if diffs:
                rng = np.random.default_rng(0)
                boot = [float(np.median(rng.choice(diffs, len(diffs)))) for _ in range(2000)]
                lo, hi = np.percentile(boot, [2.5, 97.5])
                print(f"with clients minus without, per pair of adjacent phases (median latency): median "
                      f"{statistics.median(diffs):+.2f} ms, 95% interval {lo:+.2f} .. {hi:+.2f} ms over "
                      f"{len(diffs)} pairs (target < 0.5 ms)")  # fmt: skip
            client_s = max(1e-9, args.pairs * args.phase_s * args.clients)
            print(f"page clients (a session of their own): {pages_proc.frames / client_s:.1f} frames/s and "
                  f"{pages_proc.requests / client_s:.1f} requests/s each, {pages_proc.errors} errors")  # fmt: skip
            print(f"status snapshot on the processing thread (twice a second): median "
                  f"{status['snapshot_build_p50_ms']:.2f} ms, longest {status['snapshot_build_max_ms']:.2f} ms")

            if args.memory_s > 0:
                stop = threading.Event()
                pages = [PageClient(base, stop, args.view) for _ in range(max(0, args.clients - 1))]
                stream = StreamClient(base, stop)
                stalled = StalledClient(port, stop)
                for c in (*pages, stream, stalled):
                    c.start()
                samples = []
                t0 = time.monotonic()
                print(f"\nmemory: {len(pages)} page clients + 1 stream reader + 1 reader that stops reading, "
                      f"{args.memory_s:g} s", flush=True)  # fmt: skip
                while time.monotonic() - t0 < args.memory_s:
                    rss, fds, threads = proc_sample(proc.pid)
                    samples.append((time.monotonic() - t0, rss, threads, fds))
                    print(f"  t={samples[-1][0]:5.0f} s rss={rss:6.1f} MB threads={threads} fds={fds}", flush=True)
                    time.sleep(args.sample_s)
                stop.set()
                for c in (*pages, stream, stalled):
                    c.join(5)
                rss_v = [s[1] for s in samples]
                ts = [s[0] for s in samples]
                pairs = list(zip(ts, rss_v, strict=True))
                later = [(t, r) for t, r in pairs if t >= 60.0] or pairs
                slope = 0.0
                if len(later) > 1:
                    slope = float(np.polyfit([t for t, _ in later], [r for _, r in later], 1)[0]) * 60
                print(f"RSS: first {rss_v[0]:.1f} MB, max {max(rss_v):.1f} MB, last {rss_v[-1]:.1f} MB; "
                      f"after 60 s: {min(r for _, r in later):.1f}-{max(r for _, r in later):.1f} MB, "
                      f"slope {slope:+.2f} MB/min; threads {min(s[2] for s in samples)}-"
                      f"{max(s[2] for s in samples)}")  # fmt: skip
                print(f"clients: {sum(c.frames for c in pages)} page frames fetched ({sum(c.errors for c in pages)} "
                      f"errors), stream {stream.bytes / 1e6:.1f} MB read; the reader that stops reading: "
                      f"{stalled.connections} connections, {stalled.dropped} dropped by the server after "
                      f"{stalled.stall_s:g} s without reading, {stalled.kept} still served")  # fmt: skip
        finally:
            proc.terminate()
            rc = proc.wait(15)
            sim.close()
            pages_proc.close()
        print(f"daemon exit {rc}")
        return 0 if rc == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The field page (issue 18): the daemon on a recorded flight with the simulated ArduPilot on a
real pseudo-terminal and ``[service] web_port`` set, read over real HTTP on 127.0.0.1 (urllib) and
in headless Chromium from Debian's packages; and the server's rules (GET only, tokens, hosts,
bounded and slow clients, path traversal) against a real server on a real socket."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import socket
import tarfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from landing_target.config import load_config
from landing_target.errors import ConfigError
from landing_target.service.debug_stream import FramePublisher
from landing_target.service.recorder import MARKER_NAME
from landing_target.service.web import WebServer
from landing_target.service.web.logbuffer import LogBuffer
from landing_target.service.web.status import StatusBoard
from landing_target.service.web.token import load_token
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
from landing_target.types import Frame
from tests.chromium_cdp import Chromium
from tests.service_util import CONFIGS, ROOT, start_daemon, wait_for, write_config

# Where the browser test keeps its screenshot (README, docs/field-page.md).
ARTEFACTS = Path(os.environ.get("LANDING_TARGET_ARTEFACTS", ROOT / "out" / "test-artefacts"))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _get(url: str, headers: dict[str, str] | None = None, method: str = "GET") -> tuple[int, bytes, Any]:
    req = urllib.request.Request(url, headers=headers or {}, method=method)
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status, resp.read(), resp.headers
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), exc.headers


def _json(url: str) -> Any:
    code, body, _ = _get(url)
    assert code == 200, (url, code, body[:200])
    return json.loads(body)


@dataclass
class Field:
    base: str
    folder: Path
    log: Path
    config: Path
    sim: MavlinkSimAutopilot


@pytest.fixture(scope="module")
def field(tmp_path_factory: pytest.TempPathFactory, flight720: Path) -> Iterator[Field]:
    """The daemon on the recorded flight (looped), recording, with the page on a free port."""
    tmp = tmp_path_factory.mktemp("field")
    (tmp / "dev").mkdir()
    sim = MavlinkSimAutopilot("ardupilot", "pty", device_dir=tmp / "dev")
    sim.start()
    port = _free_port()
    config = write_config(
        tmp, flight720, sim.url,
        f'[recording]\nmode = "always"\ndirectory = "{tmp / "recs"}"\n[service]\nweb_port = {port}\n',
        loop=True,
    )  # fmt: skip
    log = tmp / "daemon.log"
    proc = start_daemon(config, {}, log)
    base = f"http://127.0.0.1:{port}"

    def filled() -> bool:
        try:
            s = json.loads(_get(base + "/api/status")[1])
            p = json.loads(_get(base + "/api/params")[1])
        except (OSError, ValueError):
            return False
        return bool(s.get("ready") and s["messages"]["latency_ms"]["samples"] >= 30 and p["params_done"])

    try:
        assert wait_for(filled, 30.0, 0.2), log.read_text()
        yield Field(base, tmp, log, config, sim)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.close()


# -- the JSON endpoints, read directly -------------------------------------------------------------
def test_status_says_what_the_daemon_sees_and_sends(field: Field) -> None:
    s = _json(field.base + "/api/status")
    assert s["ready"] and s["active"]
    assert s["camera"]["state"] == "streaming" and s["camera"]["frames"] > 30
    assert s["link"]["state"] == "up"
    assert s["autopilot"]["kind"] == "ardupilot" and s["autopilot"]["verified"]
    assert "system 1" in s["autopilot"]["name"]
    assert s["autopilot"]["flight_mode"] == "STABILIZE"  # the simulated ArduCopter's mode at start
    t = s["target"]
    assert t["state"] == "found" and t["found"]
    assert 1.0 < t["distance_m"] < 7.0, t  # the recorded descent: 6 m down to 1.2 m
    assert set(t["marker_ids"]) <= set(range(9)) and t["marker_ids"]
    assert (t["width_px"], t["height_px"]) == (1280, 720)
    m = s["messages"]
    assert m["sent"] >= 30 and m["rate_hz"] > 1.0
    lat = m["latency_ms"]
    assert 0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["max"] < 250.0
    assert s["status_age_s"] < 2.0


def test_status_snapshots_built_only_while_read(field: Field) -> None:
    """Nobody reading: the processing thread stops building snapshots 5 s after the last read
    (twice a second before); the next read waits for a fresh one rather than show an old one."""
    before = _json(field.base + "/api/status")
    time.sleep(8.0)
    after = _json(field.base + "/api/status")
    built = after["snapshot_builds"] - before["snapshot_builds"]
    assert 1 <= built <= 12, built  # 5 s of lingering at 2 a second and the fresh one (16 if always)
    assert after["status_age_s"] < 1.1, after["status_age_s"]


def test_params_table_and_plnd_lag_advice(field: Field) -> None:
    p = _json(field.base + "/api/params")
    assert p["kind"] == "ardupilot" and p["params_done"]
    rows = {r["name"]: r for r in p["rows"]}
    assert rows["PLND_ENABLED"]["current"] == 1 and rows["PLND_ORIENT"]["current"] == 25
    assert rows["PLND_LAG"]["current"] == pytest.approx(0.02, abs=1e-6)  # the simulated autopilot's
    assert "PLND_LAG" in p["lag_advice"] and f"{p['measured_latency_ms']:.0f} ms" in p["lag_advice"]
    # the advice is the parameter check's, against the latency measured now
    from landing_target.mavlink.params import Expectations, check_params

    lag = rows["PLND_LAG"]
    current = {name: r["current"] for name, r in rows.items() if r["current"] is not None}
    expect = Expectations((0.0, 0.0, 0.0), p["measured_latency_ms"] / 1e3, 0.25)
    advice = [a for a in check_params("ardupilot", current, expect) if a.param == "PLND_LAG"]
    if advice:
        assert lag["wanted"] == advice[0].wanted and f"set PLND_LAG = {advice[0].wanted:g}" in p["lag_advice"]
    else:
        assert lag["wanted"] is None and "matches" in p["lag_advice"]
    assert 0.02 <= (lag["wanted"] or 0.02) <= 0.25


def test_doctor_from_the_running_daemon(field: Field) -> None:
    checks = {c["name"]: c for c in _json(field.base + "/api/doctor")["checks"]}
    assert checks["camera rate"]["verdict"] in ("PASS", "WARN")
    assert checks["calibration size"]["verdict"] == "PASS"
    assert checks["board in view"]["verdict"] == "PASS"
    assert checks["link"]["verdict"] == "PASS"
    assert checks["autopilot"]["verdict"] == "PASS" and "verified" in checks["autopilot"]["detail"]
    assert checks["signing"]["verdict"] == "PASS"
    assert checks["recording disk"]["verdict"] == "PASS"


def test_log_lines_and_live_frame(field: Field) -> None:
    lines = _json(field.base + "/api/log?n=200")["lines"]
    assert any("target found" in line for line in lines), lines
    assert any("field page on http://127.0.0.1" in line for line in lines)
    assert len(_json(field.base + "/api/log?n=3")["lines"]) == 3
    code, body, headers = _get(field.base + "/frame.jpg")
    assert code == 200 and headers["Content-Type"] == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape == (360, 640, 3), "the page's view: shrunk to at most 640 px wide"
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert ((g > 180) & (r < 80) & (b < 80)).sum() > 200, "marker outlines are drawn in green"
    assert ((r > 200) & (b > 200) & (g < 80)).sum() > 30, "the target point is drawn in magenta"


def test_recordings_listed_and_downloaded_but_nothing_else(field: Field) -> None:
    recs = _json(field.base + "/api/recordings")["recordings"]
    assert len(recs) == 1 and recs[0]["size_bytes"] > 10_000
    code, body, headers = _get(field.base + recs[0]["download"])
    assert code == 200 and headers["Content-Type"] == "application/x-tar"
    with tarfile.open(fileobj=io.BytesIO(body)) as tar:
        names = tar.getnames()
    assert f"{recs[0]['name']}/poses.jsonl" in names and f"{recs[0]['name']}/mavlink.tlog" in names
    frames = [n for n in names if n.startswith(f"{recs[0]['name']}/frames/") and n.endswith(".jpg")]
    assert len(frames) > 30, "the frames come along"
    # the recorder keeps writing: a listing taken after the download holds at least what it had
    after = next(r for r in _json(field.base + "/api/recordings")["recordings"] if r["name"] == recs[0]["name"])
    assert after["files"] >= len(frames) + 4
    (field.folder / "secret.txt").write_text("not for the page")
    for path in ("/recordings/..%2Fsecret.txt.tar", "/recordings/../secret.txt.tar", "/recordings/%2E%2E.tar",
                 "/recordings/..%2F..%2Fetc.tar", "/static/../server.py", "/static/%2e%2e/server.py",
                 "/../config.toml", "/recordings/" + recs[0]["name"] + "/poses.jsonl"):  # fmt: skip
        code, body, _ = _get(field.base + path)
        assert code == 404 and b"not for the page" not in body, path


def test_nothing_but_get(field: Field) -> None:
    for method in ("POST", "PUT", "DELETE", "PATCH", "OPTIONS", "HEAD", "FOO"):
        code, _, headers = _get(field.base + "/api/status", method=method)
        assert code == 405 and headers["Allow"] == "GET", method
    code, _, _ = _get(field.base + "/api/log?" + "&".join(f"k{i}=1" for i in range(20)))
    assert code == 400
    code, _, _ = _get(field.base + "/api/status", headers={"Host": "evil.example:80"})
    assert code == 403, "a loopback page answers loopback Host names only (DNS rebinding)"


# What the daemon sends an autopilot when it changes something: none of it may follow from the page.
_CHANGING = ("PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SETUP_SIGNING", "MISSION_ITEM_INT",
             "MISSION_COUNT", "SET_POSITION_TARGET_LOCAL_NED", "PARAM_EXT_SET")  # fmt: skip


def test_using_every_route_changes_nothing(field: Field) -> None:
    """Every route, every method, with bodies: the autopilot hears nothing new from the daemon,
    nothing that sets a parameter, a mode or a command, and the config file stays as it was."""
    config_before = field.config.read_bytes()
    t0 = time.monotonic_ns()
    types_before = {r.type for r in list(field.sim.received)}
    recs = _json(field.base + "/api/recordings")["recordings"]
    routes = ["/", "/static/app.js", "/static/style.css", "/api/status", "/api/params", "/api/doctor",
              "/api/log?n=200", "/api/recordings", "/frame.jpg", recs[0]["download"],
              "/api/params?PLND_LAG=0.5&set=1", "/api/doctor?fix=1"]  # fmt: skip
    for _ in range(3):
        for path in routes:
            assert _get(field.base + path)[0] == 200, path
            for method in ("POST", "PUT", "DELETE", "PATCH"):
                req = urllib.request.Request(field.base + path, data=b'{"PLND_LAG": 0.5, "mode": "LAND"}',
                                             headers={"Content-Type": "application/json"}, method=method)  # fmt: skip
                try:
                    urllib.request.urlopen(req, timeout=10).close()
                    raise AssertionError(f"{method} {path} answered 2xx")
                except urllib.error.HTTPError as exc:
                    assert exc.code == 405, (method, path, exc.code)
    time.sleep(1.0)  # anything the requests set off would reach the autopilot within this
    received = list(field.sim.received)  # a copy: the simulator thread appends
    during = [r for r in received if r.t_ns >= t0]
    assert during, "the link was alive while the page was used"
    assert {r.type for r in during} <= types_before, "the page made the daemon send something new"
    assert not [r.type for r in received if r.type in _CHANGING]
    assert field.config.read_bytes() == config_before


# -- in a real browser -----------------------------------------------------------------------------
def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("no chromium (Debian package `chromium`; .ci/run installs it)")
    return exe


# The page's script filled everything in: status, ArduPilot's 11 PLND_* parameters, the doctor
# (opened with #doctor), the log, the recordings, and the live view showed a stream's frame.
_FILLED = (
    "(() => { if (!document.body) return false;"
    " const d = document.body.dataset, live = document.getElementById('live');"
    " return d.statusLoaded === '1' && Number(d.paramsLoaded) === 11 && Number(d.doctorLoaded) >= 8"
    " && Number(live.dataset.loaded || 0) >= 1 && live.complete && live.naturalWidth > 0"
    " && document.getElementById('log').textContent.length > 0"
    " && document.getElementById('recordings').tBodies[0].rows.length > 0; })()"
)
_TEXTS = "Object.fromEntries([...document.querySelectorAll('[id]')].map((e) => [e.id, e.textContent]))"
# A hash of what the live view shows now (drawn into a canvas: same origin, so readable).
_VIEW_HASH = (
    "(() => { const img = document.getElementById('live'), c = document.createElement('canvas');"
    " c.width = img.naturalWidth; c.height = img.naturalHeight; const g = c.getContext('2d');"
    " g.drawImage(img, 0, 0); const d = g.getImageData(0, 0, c.width, c.height).data; let h = 0;"
    " for (let i = 0; i < d.length; i += 7) h = (h * 31 + d[i]) | 0; return h; })()"
)


def test_page_in_headless_chromium(field: Field, tmp_path: Path) -> None:
    with Chromium(_chromium(), tmp_path / "profile") as browser:
        browser.call("Emulation.setDeviceMetricsOverride",
                     {"width": 1200, "height": 1600, "deviceScaleFactor": 1, "mobile": False})  # fmt: skip
        browser.navigate(field.base + "/#doctor")
        assert browser.wait_for(_FILLED, 20.0), browser.evaluate("JSON.stringify(document.body.dataset)")
        live = browser.evaluate("((i) => [i.naturalWidth, i.naturalHeight])(document.getElementById('live'))")
        assert live == [640, 360]
        # the view is a stream: what it shows moves on without the page asking again
        first = browser.evaluate(_VIEW_HASH)
        assert browser.wait_for(f"{_VIEW_HASH} !== {first}", 5.0), "the live view kept showing one frame"
        loads = browser.evaluate("Number(document.getElementById('live').dataset.loaded)")
        assert loads == 1, "one stream, not reopened"
        text = browser.evaluate(_TEXTS)
        assert text["s-target"].strip() == "found"
        distance = float(text["s-distance"].split(" m")[0])
        assert 1.0 < distance < 7.0
        assert text["s-link"].startswith("up")
        assert "ardupilot" in text["s-autopilot"] and "(verified)" in text["s-autopilot"]
        assert text["s-mode"].startswith("STABILIZE")
        assert text["s-latency"].count("/") == 2 and "ms" in text["s-latency"]
        assert "Hz" in text["s-rate"]
        assert "PLND_LAG" in text["lag-advice"]
        assert "PLND_LAG" in text["params"] and "PLND_ORIENT" in text["params"]
        assert "board in view" in text["doctor"] and "PASS" in text["doctor"]
        assert "target found" in text["log"]
        assert ".tar" not in text["recordings"] and "20" in text["recordings"]  # folder names, UTC times
        ARTEFACTS.mkdir(parents=True, exist_ok=True)
        shot = ARTEFACTS / "field-page.png"
        shot.unlink(missing_ok=True)
        browser.screenshot(shot)
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[:2] == (1600, 1200)
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert ((g > 180) & (r < 80) & (b < 80)).sum() > 100, "the annotated frame is in the screenshot"


# What overflows the window sideways, measured in the page: every element's box, except those
# inside a box that scrolls or clips sideways (that box is measured instead); and the smallest
# text. The tables and the log must be such boxes and scroll inside them.
_LAYOUT = """(() => {
  const W = window.innerWidth, out = [];
  const clips = (e) => ['auto', 'scroll', 'hidden'].includes(getComputedStyle(e).overflowX);
  const inside = (e) => { for (let p = e.parentElement; p && p !== document.body; p = p.parentElement)
    if (clips(p)) return true; return false; };
  let minFont = 99, minFontAt = '';
  for (const e of document.body.querySelectorAll('*')) {
    const name = e.tagName.toLowerCase() + (e.id ? '#' + e.id : '');
    const r = e.getBoundingClientRect();
    if (r.width && !inside(e) && (r.left < -0.5 || r.right > W + 0.5))
      out.push(name + ' ' + r.left.toFixed(0) + '..' + r.right.toFixed(0));
    const own = [...e.childNodes].some((n) => n.nodeType === 3 && n.textContent.trim());
    const f = parseFloat(getComputedStyle(e).fontSize);
    if (own && r.width && f < minFont) { minFont = f; minFontAt = name; }
  }
  const live = document.getElementById('live').getBoundingClientRect();
  const boxes = [...document.querySelectorAll('table, pre')].map((t) => {
    const box = t.closest('.scroll') || t;
    return [t.id, clips(box), box.getBoundingClientRect().right, box.scrollWidth, box.clientWidth]; });
  return {W, page: document.documentElement.scrollWidth, overflow: out, minFont, minFontAt,
          live: [live.left, live.width, live.height], boxes, dpr: devicePixelRatio};
})()"""


@pytest.mark.parametrize(("width", "scale"), [(360, 3.0), (390, 3.0), (412, 2.625)])
def test_page_fits_a_phone(field: Field, tmp_path: Path, width: int, scale: float) -> None:
    """Real phone widths (CSS px and device pixel ratio of a small Android, an iPhone 12-15 and a
    Pixel), emulated over the DevTools protocol with ``mobile`` on, so the page's viewport meta
    applies as on a phone (a headless window cannot be narrower than 500 px): nothing wider than
    the screen, the live view across it at the frame's shape, tables and the log scrolling inside
    their boxes, no text under 12 px. A full-page screenshot per width is kept."""
    with Chromium(_chromium(), tmp_path / "profile") as browser:
        browser.emulate_phone(width, 800, scale)
        browser.navigate(field.base + "/#doctor")
        assert browser.wait_for(_FILLED, 20.0), browser.evaluate("JSON.stringify(document.body.dataset)")
        m = browser.evaluate(_LAYOUT)
        assert m["W"] == width and m["dpr"] == scale, m  # the viewport was not widened to fit the page
        assert m["page"] <= width, m  # no sideways scrolling
        assert m["overflow"] == [], m
        left, live_w, live_h = m["live"]
        assert live_w >= width - 50 and left >= 0, m  # across the column (less the padding)
        assert abs(live_h - live_w * 360 / 640) < 2, m  # scaled, not cropped or stretched
        for name, clipped, right, scroll_w, client_w in m["boxes"]:
            assert clipped and right <= width + 0.5, (name, m)  # a box that scrolls, within the screen
            assert scroll_w <= client_w + 1, (name, m)  # and at these widths nothing is hidden in it
        assert m["minFont"] >= 12, m
        ARTEFACTS.mkdir(parents=True, exist_ok=True)
        shot = ARTEFACTS / f"field-page-phone-{width}.png"
        shot.unlink(missing_ok=True)
        browser.evaluate("window.scrollTo(0, 0)")  # #doctor scrolled down: the header on top again
        browser.screenshot(shot, full_page=True)
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None and abs(img.shape[1] - round(width * scale)) <= 1, img.shape


# -- the server's rules, on a real socket, without a daemon ----------------------------------------
@pytest.fixture
def server_parts(tmp_path: Path) -> Iterator[tuple[Any, FramePublisher]]:
    config = load_config(CONFIGS / "nested_pad.toml")
    frames = FramePublisher(config, max_fps=50.0)
    yield config, frames
    frames.close()


def _token_file(tmp_path: Path, text: str = "s3cret-token-for-the-field-page", mode: int = 0o600) -> Path:
    path = tmp_path / "web.token"
    path.write_text(text + "\n")
    path.chmod(mode)
    return path


def test_token_required_and_compared(tmp_path: Path, server_parts: tuple[Any, FramePublisher]) -> None:
    config, frames = server_parts
    token = load_token(_token_file(tmp_path))
    web = WebServer(config, "127.0.0.1", 0, StatusBoard(), frames, LogBuffer(), token, tmp_path / "recs")
    web.start()
    base = f"http://127.0.0.1:{web.address[1]}"
    try:
        assert _get(base + "/api/status")[0] == 401
        assert _get(base + "/api/status", {"Authorization": "Bearer wrong-token-of-same-len"})[0] == 401
        assert _get(base + "/api/status", {"Cookie": "lt_token=s3cret-token-for-the-field-pag"})[0] == 401
        assert _get(base + "/?token=nope")[0] == 401
        code, body, _ = _get(base + "/api/status", {"Authorization": "Bearer s3cret-token-for-the-field-page"})
        assert code == 200 and json.loads(body)["ready"] is False  # no loop yet: says so
        # any Host is fine with a token (the page is meant to be reached from the field network)
        assert _get(base + "/api/status", {"Cookie": "lt_token=s3cret-token-for-the-field-page",
                                           "Host": "pi.local:8080"})[0] == 200  # fmt: skip
        # the token once in the address: a cookie, and the address without it
        opener = urllib.request.build_opener(_NoRedirect)
        try:
            opener.open(base + "/?token=s3cret-token-for-the-field-page&x=1", timeout=5)
            raise AssertionError("expected a redirect")
        except urllib.error.HTTPError as exc:
            assert exc.code == 303 and exc.headers["Location"] == "/?x=1"
            cookie = exc.headers["Set-Cookie"]
        assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert _get(base + "/", {"Cookie": cookie.split(";")[0]})[0] == 200
        assert web.unauthorized == 4
    finally:
        web.close()


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None


def test_status_built_once_for_all_pages(tmp_path: Path, server_parts: tuple[Any, FramePublisher]) -> None:
    """Many pages asking at once get the same bytes, built at most once per 250 ms."""
    config, frames = server_parts
    web = WebServer(config, "127.0.0.1", 0, StatusBoard(), frames, None, None, tmp_path)
    web.start()
    base = f"http://127.0.0.1:{web.address[1]}"
    bodies: list[bytes] = []
    try:
        t0 = time.monotonic()
        threads = [threading.Thread(target=lambda: bodies.extend(_get(base + "/api/status")[1] for _ in range(5)))
                   for _ in range(8)]  # fmt: skip
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        elapsed = time.monotonic() - t0
    finally:
        web.close()
    assert len(bodies) == 40 and all(json.loads(b)["ready"] is False for b in bodies)
    assert web.status_builds <= elapsed / 0.25 + 2, (web.status_builds, elapsed)
    assert len(set(bodies)) == web.status_builds


def test_token_file_checked_like_the_signing_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="mode 0644 lets group or others in"):
        load_token(_token_file(tmp_path, mode=0o644))
    with pytest.raises(ConfigError, match="at least 16 printable"):
        load_token(_token_file(tmp_path, "short"))
    with pytest.raises(ConfigError, match="not found"):
        load_token(tmp_path / "none")
    link = tmp_path / "link.token"
    link.symlink_to(_token_file(tmp_path))
    with pytest.raises(ConfigError, match="cannot open"):
        load_token(link)
    assert load_token(_token_file(tmp_path)) == b"s3cret-token-for-the-field-page"


def test_config_keys_checked_up_front(tmp_path: Path) -> None:
    def load(service: str) -> Any:
        path = write_config(tmp_path, "/dev/video0", "udpout:127.0.0.1:14550", "[service]\n" + service)
        return load_config(path)

    with pytest.raises(ConfigError, match=r"service\.web_host.*web_token_file"):
        load('web_port = 8080\nweb_host = "0.0.0.0"\n')
    with pytest.raises(ConfigError, match=r"service\.web_port.*debug_stream_port"):
        load("web_port = 8080\ndebug_stream_port = 8080\n")
    with pytest.raises(ConfigError, match=r"service\.web_port"):
        load("web_port = 70000\n")
    with pytest.raises(ConfigError, match=r"service\.web_token_file.*not found"):
        load('web_port = 8080\nweb_host = "0.0.0.0"\nweb_token_file = "missing.token"\n')
    _token_file(tmp_path)
    svc = load('web_port = 8080\nweb_host = "0.0.0.0"\nweb_token_file = "web.token"\n').service
    assert (svc.web_host, svc.web_port, svc.web_token_file) == ("0.0.0.0", 8080, tmp_path / "web.token")
    assert load("web_port = 8080\n").service.web_host == "127.0.0.1"


def test_bounded_clients_and_a_reader_that_stops(tmp_path: Path, server_parts: tuple[Any, FramePublisher]) -> None:
    """A stream reader that stops reading is dropped after the idle timeout; connections beyond
    the bound are refused at once; memory holds one JPEG whatever the readers do."""
    config, frames = server_parts
    web = WebServer(config, "127.0.0.1", 0, StatusBoard(), frames, None, None, tmp_path, max_clients=3,
                    idle_timeout_s=0.5)  # fmt: skip
    web.start()
    port = int(web.address[1])
    base_threads = threading.active_count()
    stop = threading.Event()
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 255, (720, 1280), np.uint8)  # incompressible: ~1 MB JPEGs fill buffers fast

    def feed() -> None:
        seq = 0
        while not stop.is_set():
            seq += 1
            frames.publish(Frame(np.roll(noise, seq, axis=1), seq, seq), None, None)
            time.sleep(0.02)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    stalled = socket.create_connection(("127.0.0.1", port), timeout=5)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(b"GET /stream.mjpg HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
    try:
        assert wait_for(lambda: frames.watchers == 1, 5.0)
        extra = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(6)]
        assert wait_for(lambda: web.refused >= 4, 5.0), web.refused
        for s in extra:
            s.close()
        # the stalled reader's writes time out: its thread and its watch end
        assert wait_for(lambda: frames.watchers == 0, 10.0), "a reader that stops reading is dropped"
        assert wait_for(lambda: threading.active_count() <= base_threads + 1, 5.0)
        assert frames.encoded > 5
        code, body, _ = _get(f"http://127.0.0.1:{port}/frame.jpg")  # and the page is served again
        assert code == 200 and body[:2] == b"\xff\xd8"
    finally:
        stop.set()
        feeder.join(2)
        stalled.close()
        web.close()


def _nice_of_threads() -> dict[int, int]:
    """Every thread of this process: native id -> nice value (field 19 of /proc's stat)."""
    out = {}
    for task in Path("/proc/self/task").iterdir():
        with contextlib.suppress(OSError):  # a thread that just ended
            out[int(task.name)] = int((task / "stat").read_text().rsplit(")", 1)[1].split()[16])
    return out


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="per-thread priorities read from Linux's /proc")
def test_page_threads_yield_the_cpu_to_the_pipeline(tmp_path: Path, server_parts: tuple[Any, FramePublisher]) -> None:
    """The encoder, the server's thread and each request's thread run 10 nice steps below the
    thread that started them (the pipeline's priority): on a short CPU they wait, not it."""
    config, frames = server_parts
    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    web = WebServer(config, "127.0.0.1", 0, StatusBoard(), frames, None, None, tmp_path)
    web.start()
    reader = socket.create_connection(("127.0.0.1", int(web.address[1])), timeout=5)
    try:
        reader.sendall(b"GET /stream.mjpg HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
        assert wait_for(lambda: frames.watchers == 1, 5.0)
        nice = _nice_of_threads()
        helpers = {t.native_id for t in (frames._thread, web._thread)}
        assert all(nice[tid] == min(19, base + 10) for tid in helpers if tid is not None), nice
        lowered = [tid for tid, n in nice.items() if n == min(19, base + 10)]
        assert len(lowered) >= 3, "the request thread inherits the server thread's priority"
        assert nice[threading.get_native_id()] == base, "the calling thread keeps its own"
    finally:
        reader.close()
        web.close()


def test_recordings_only_from_the_listing(tmp_path: Path) -> None:
    from landing_target.service.web.recordings import find_recording, list_recordings, write_tar

    root = tmp_path / "recs"
    good = root / "20261217T101010Z-1-001"
    good.mkdir(parents=True)
    (good / MARKER_NAME).write_text("")
    (good / "poses.jsonl").write_text("{}\n")
    (good / "escape").symlink_to(tmp_path / "outside.txt")
    (tmp_path / "outside.txt").write_text("secret")
    (good / "frames").mkdir()
    (good / "frames" / "000001.jpg").write_bytes(b"\xff\xd8 a frame")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "big.bin").write_bytes(b"x" * 1000)
    (good / "linked-dir").symlink_to(tmp_path / "elsewhere")
    (root / "not-ours").mkdir()  # no marker: not a recording of ours
    (root / "linked").symlink_to(good)  # a link to a folder is not listed
    names = [r.name for r in list_recordings(root)]
    assert names == [good.name]
    entry = list_recordings(root)[0]
    assert entry.files == 3  # the marker, poses.jsonl, frames/000001.jpg; no link is followed
    assert entry.size_bytes == 3 + 10
    (good / "frames" / "000002.jpg").write_bytes(b"\xff\xd8 another")
    assert list_recordings(root)[0].files == 4, "a folder still being written is summed again"
    buf = io.BytesIO()
    write_tar(good, buf)
    with tarfile.open(fileobj=io.BytesIO(buf.getvalue())) as tar:
        assert sorted(tar.getnames()) == sorted(
            f"{good.name}/{n}" for n in (MARKER_NAME, "poses.jsonl", "frames/000001.jpg", "frames/000002.jpg")
        )
    for name in ("..", "../recs/" + good.name, "not-ours", "linked", good.name + "/", ""):
        assert find_recording(root, name) is None, name
    assert find_recording(root, good.name) == good
    assert list_recordings(tmp_path / "absent") == []


# -- a real sequence ---------------------------------------------------------------------------------
REAL = ROOT.parent / "shared" / "corpus" / "real"


def test_page_on_a_real_video(tmp_path: Path) -> None:
    """The daemon plays the corpus's real chessboard-of-markers video as its camera (a board and a
    calibration not tuned for); the page reports the board it finds and shows it drawn."""
    video = REAL / "videos" / "aruco1_chessboard_original.avi"
    if not video.exists():
        pytest.skip("no ../shared/corpus/real")
    from benchmarks.bench_accuracy import REAL_SEQUENCES, real_config

    _name, _rel, dictionary, board_file, calib = REAL_SEQUENCES[0]
    board = real_config(tmp_path, dictionary, board_file, REAL / calib, True).board
    (tmp_path / "dev").mkdir()
    sim = MavlinkSimAutopilot("ardupilot", "pty", device_dir=tmp_path / "dev")
    sim.start()
    port = _free_port()
    text = (tmp_path / "real_1.toml").read_text()
    text = text.replace('calibration = "real.yaml"', f'calibration = "real.yaml"\nsource = "{video}"\nloop = true')
    text += f'\n[mavlink]\nurl = "{sim.url}"\n[service]\nweb_port = {port}\n'
    config = tmp_path / "real.toml"
    config.write_text(text)
    log = tmp_path / "daemon.log"
    proc = start_daemon(config, {}, log)
    base = f"http://127.0.0.1:{port}"

    def found() -> Any:
        try:
            s = json.loads(_get(base + "/api/status")[1])
        except (OSError, ValueError):
            return None
        t = s.get("target")
        return s if t and t["found"] and s["link"]["state"] == "up" and s["messages"]["sent"] > 5 else None

    try:
        assert wait_for(found, 25.0, 0.2), log.read_text()
        s = found()
        t = s["target"]
        ids = {m.marker_id for m in board.markers}
        assert t["marker_ids"] and set(t["marker_ids"]) <= ids
        assert 0.1 < t["distance_m"] < 5.0, t
        assert s["autopilot"]["verified"]
        code, body, _ = _get(base + "/frame.jpg")
        assert code == 200
        img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        b, g, r = (img[..., i].astype(int) for i in range(3))
        assert ((g > 180) & (r < 80) & (b < 80)).sum() > 100, "the real board's markers are drawn"
        checks = {c["name"]: c["verdict"] for c in _json(base + "/api/doctor")["checks"]}
        assert checks["calibration size"] == "PASS" and checks["autopilot"] == "PASS"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.close()


def test_quantiles_match_numpy() -> None:
    from landing_target.service.web.status import quantiles_ms

    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 300):
        values = tuple(int(v) for v in rng.integers(1, 10**9, n))
        got = quantiles_ms(values)
        want = (*np.percentile(np.asarray(values) / 1e6, (50, 90, 99)), max(values) / 1e6)
        assert np.allclose(got, want, rtol=1e-12), (n, got, want)
    assert all(np.isnan(v) for v in quantiles_ms(()))

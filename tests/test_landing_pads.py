"""Several pads in one config (issue 15, item 4): the config, the choice, the switch at run time,
and the pipeline fitting the chosen pad alone, on rendered frames and on a real video."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.camera.calibration import load_calibration, write_calibration
from landing_target.camera.sources import VideoFileSource
from landing_target.config import load_config
from landing_target.errors import ConfigError
from landing_target.pipeline import Pipeline
from landing_target.replay import replay
from landing_target.sim.scene_pads import scene_board
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import Frame
from landing_target.vision.pads import PadFileWatcher, PadSelector

ROOT = Path(__file__).resolve().parents[1]
CALIB = (ROOT / "configs" / "camera_1280x720.yaml").read_text()

BASE = """
[camera]
calibration = "cam.yaml"
[board]
dictionary = "DICT_4X4_50"
[[board.markers]]
id = 3
center_m = [0.0, 0.0]
size_m = 0.2
"""

TWO = BASE + """
[landing]
board_name = "home"
pad = "dock"
[[landing.pads]]
name = "dock"
[[landing.pads.markers]]
id = 7
center_m = [0.0, 0.0]
size_m = 0.3
[[landing.pads.markers]]
id = 8
center_m = [0.3, 0.0]
size_m = 0.2
"""


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "cam.yaml").write_text(CALIB)
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_a_config_without_landing_has_its_board_as_the_one_pad(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.landing is None
    assert cfg.pad_set.names == ("board",)
    assert cfg.pad_set.detection_board is cfg.board


def test_two_pads_load_with_names_ids_and_the_chosen_one(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, TWO))
    assert cfg.landing is not None
    pads = cfg.pad_set
    assert pads.names == ("home", "dock")
    assert pads.initial == "dock"
    assert pads.pad("home").board.ids == {3}  # type: ignore[union-attr]
    assert pads.pad("dock").board.ids == {7, 8}  # type: ignore[union-attr]
    assert pads.all_ids == {3, 7, 8}
    assert pads.detection_board.ids == {3, 7, 8}
    assert cfg.board.ids == {3}  # [board] is still the home pad, as written


def test_a_grid_pad_and_a_dictionary_file_are_read_as_for_board(tmp_path: Path) -> None:
    text = BASE + '[landing]\n[[landing.pads]]\nname = "g"\n[landing.pads.grid]\n' + (
        "markers_x = 2\nmarkers_y = 1\nmarker_size_m = 0.1\ngap_m = 0.02\nfirst_id = 20\n"
    )
    cfg = load_config(write(tmp_path, text))
    g = cfg.pad_set.pad("g")
    assert g is not None and g.board.ids == {20, 21} and g.board.kind == "grid"
    assert cfg.pad_set.initial == "board"  # pad defaults to the [board] pad


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        (TWO.replace("id = 8", "id = 3"), "landing.pads[0].markers", "id 3 is also on pad 'home'"),
        (TWO.replace('pad = "dock"', 'pad = "nope"'), "landing.pad", "'nope' is not one of the pads: home, dock"),
        (TWO.replace('name = "dock"', 'name = "do ck"'), "landing.pads[0].name", "is not a pad name"),
        (TWO.replace('name = "dock"', 'name = "home"'), "landing.pads[0].name", "used twice"),
        (TWO.replace('name = "dock"', 'name = "dock"\ndictionary = "DICT_5X5_50"'), "landing.pads[0].dictionary",
         "[board]'s dictionary"),
        (TWO.replace("id = 8", "id = 99"), "landing.pads[0].markers[1].id", "99"),
        (TWO.replace("size_m = 0.3", "size_m = -1.0"), "landing.pads[0].markers[0].size_m", "-1 is out of range"),
        (TWO.replace('pad = "dock"', 'pad = "dock"\npad_file = "/nonexistent-dir/pad"'), "landing.pad_file",
         "does not exist"),
        (TWO.replace('pad = "dock"', 'pad = "dock"\nspeed = 3'), "landing.speed", "unknown key"),
    ],
)
def test_bad_landing_config_is_one_clear_error(tmp_path: Path, text: str, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(write(tmp_path, text))
    assert exc.value.key == key, str(exc.value)
    assert words in str(exc.value)


def test_the_cli_says_a_bad_pad_in_one_line(tmp_path: Path) -> None:
    path = write(tmp_path, TWO.replace('pad = "dock"', 'pad = "nope"'))
    proc = subprocess.run(
        [sys.executable, "-m", "landing_target", "board", "--config", str(path), "--out", str(tmp_path / "p.svg")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "landing.pad" in lines[0] and "c.toml" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_the_pad_file_switches_the_pad_and_bad_content_keeps_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    cfg = load_config(write(tmp_path, TWO))
    sel = PadSelector(cfg.pad_set)
    f = tmp_path / "pad"
    w = PadFileWatcher(f, sel, interval_s=0.0)
    w.poll(0.0)  # no file yet: nothing asked
    assert sel.current.name == "dock"
    f.write_text("home\n")
    w.poll(1.0)
    assert sel.current.name == "home" and sel.switches == 1
    w.poll(2.0)  # unchanged file: not read again, no second switch
    assert sel.switches == 1
    tmp = tmp_path / "pad.new"
    tmp.write_text("nowhere")
    os.replace(tmp, f)  # an atomic rename, as a mission script would write it
    w.poll(3.0)
    assert sel.current.name == "home" and sel.refused == 1
    assert any("'nowhere'" in r.getMessage() and "keeping 'home'" in r.getMessage() for r in caplog.records)
    f.write_bytes(b"x" * 1000)
    w.poll(4.0)
    assert sel.current.name == "home"
    f.write_bytes(b"\xff\xfe")
    w.poll(5.0)
    assert sel.current.name == "home"
    f.write_text("  dock  ")
    w.poll(6.0)
    assert sel.current.name == "dock" and sel.switches == 2


def test_the_pad_file_is_looked_at_no_more_often_than_its_interval(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, TWO))
    sel = PadSelector(cfg.pad_set)
    f = tmp_path / "pad"
    w = PadFileWatcher(f, sel, interval_s=0.5)
    w.poll(10.0)
    f.write_text("home")
    w.poll(10.2)
    assert sel.current.name == "dock"
    w.poll(10.6)
    assert sel.current.name == "home"


# -- the pipeline: rendered frames with both pads in view ---------------------------------------

SIM_CONFIG = ROOT / "sitl" / "two_pads_640x360.toml"


def _hover_frames(n: int, offset_ne: tuple[float, float], seed: int = 3) -> tuple[list[Frame], np.ndarray, np.ndarray]:
    """Frames of a camera 5 m above bravo (the origin), alpha at ``offset_ne`` also in view.
    Returns the frames, bravo's and alpha's landing points in the camera frame."""
    cfg = load_config(SIM_CONFIG)
    scene = scene_board(cfg, (("alpha", offset_ne),))
    renderer = BoardRenderer(cfg.camera.model, scene, supersample=2)
    rvec = np.array([np.pi - 0.04, 0.03, 0.25])  # looking down, a little tilted and turned
    tvec = np.array([-0.3, 0.1, 5.0])
    r, _ = cv2.Rodrigues(rvec)
    alpha_cam = r @ np.array([offset_ne[1], offset_ne[0], 0.0]) + tvec
    base = renderer.render_linear(rvec, tvec)
    rng = np.random.default_rng(seed)
    look = Appearance(noise_sigma=2.0, blur_sigma_px=0.6)
    period = round(1e9 / 15)
    frames = [Frame(renderer.shade(base, rvec, tvec, look, rng), i * period, i) for i in range(n)]
    return frames, tvec, alpha_cam


def test_the_pipeline_fits_the_chosen_pad_and_counts_the_other(tmp_path: Path) -> None:
    frames, bravo_cam, alpha_cam = _hover_frames(12, (0.8, 1.2))
    cfg = load_config(SIM_CONFIG)
    pipe = Pipeline(cfg)
    results = [pipe.process(f) for f in frames]
    assert all(r.target is not None for r in results[2:])
    for r in results[2:]:
        assert r.target is not None
        assert r.pad == "bravo"
        assert set(r.target.marker_ids) <= set(range(10, 19))
        assert set(r.other_pad_ids) <= set(range(0, 9)) and len(r.other_pad_ids) >= 5
        assert r.foreign_ids == ()
        assert np.linalg.norm(r.target.camera_xyz_m - bravo_cam) < 0.02
    assert pipe.other_pad_ids_seen >= 5 * len(frames)

    # Switched at run time (as the pad file does): the next frame is alpha's, with no lag from
    # the filter's bravo track.
    assert pipe.pads.select("alpha")
    r = pipe.process(replace(frames[0], t_capture_ns=frames[-1].t_capture_ns + 66_666_667, seq=99))
    assert r.pad == "alpha" and r.target is not None
    assert set(r.target.marker_ids) <= set(range(0, 9))
    assert set(r.other_pad_ids) <= set(range(10, 19))
    assert np.linalg.norm(r.target.camera_xyz_m - alpha_cam) < 0.03
    assert not pipe.pads.select("charlie") and pipe.pads.current.name == "alpha"


def test_without_the_landing_table_the_other_pads_markers_are_foreign(tmp_path: Path) -> None:
    frames, _, _ = _hover_frames(4, (0.8, 1.2))
    text = SIM_CONFIG.read_text().split("[landing]")[0]
    calib = ROOT / "sitl" / "camera_640x360.yaml"
    text = text.replace('calibration = "camera_640x360.yaml"', f'calibration = "{calib}"')
    p = tmp_path / "one.toml"
    p.write_text(text + '\n[detector]\nbackend = "opencv"\n')
    pipe = Pipeline(load_config(p))  # alpha only: bravo's markers are not on any pad
    results = [pipe.process(f) for f in frames]
    r = results[-1]
    assert r.target is not None and set(r.target.marker_ids) <= set(range(0, 9))
    assert all(x.other_pad_ids == () for x in results)
    assert set(results[0].foreign_ids) >= {15, 16}  # the full search at the start sees them


# -- the real video: the chessboard's markers as two pads ---------------------------------------


def _real_pads_config(
    tmp_path: Path, corpus: Path, split: bool, chosen: str = "top"
) -> tuple[Path, dict[str, np.ndarray]]:
    """The aruco1 chessboard (18 markers) as one board, or as two pads: "top" (the markers of
    the board's upper half) and "bottom", each with its origin at its markers' centroid. Returns
    the config and each pad's origin in the whole board's frame."""
    from landing_target.corpus import aruco1_board

    write_calibration(load_calibration(corpus / "calib" / "aruco1_chessboard_intrinsics.yml"), tmp_path / "real.yaml")
    board = aruco1_board(corpus / "boards" / "aruco1_chessboardinfo_meters.yml")
    items = {}
    for marker_id, c in sorted(board.items()):
        centre = c.mean(axis=0)
        items[marker_id] = (float(centre[0]), -float(centre[1]), float(np.linalg.norm(c[1] - c[0])))
    groups = {"top": [i for i, v in items.items() if v[1] >= 0], "bottom": [i for i, v in items.items() if v[1] < 0]}
    origins = {k: np.array([np.mean([items[i][0] for i in ids]), np.mean([items[i][1] for i in ids]), 0.0])
               for k, ids in groups.items()}  # fmt: skip

    def markers(table: str, ids: list[int], origin: np.ndarray) -> str:
        return "".join(
            f"\n[[{table}]]\nid = {i}\ncenter_m = [{items[i][0] - origin[0]:.5f}, {items[i][1] - origin[1]:.5f}]\n"
            f"size_m = {items[i][2]:.5f}\n"
            for i in ids
        )

    text = '[camera]\ncalibration = "real.yaml"\n\n[board]\ndictionary = "DICT_ARUCO_ORIGINAL"\n'
    if not split:
        text += markers("board.markers", sorted(items), np.zeros(3))
    else:
        text += markers("board.markers", groups["top"], origins["top"])
        text += f'\n[landing]\nboard_name = "top"\npad = "{chosen}"\n\n[[landing.pads]]\nname = "bottom"\n'
        text += markers("landing.pads.markers", groups["bottom"], origins["bottom"])
    text += '\n[detector]\nbackend = "opencv"\n'
    path = tmp_path / f"real_{int(split)}_{chosen}.toml"
    path.write_text(text)
    return path, origins


@pytest.mark.parametrize("chosen", ["top", "bottom"])
def test_real_video_two_pads_each_lands_where_the_whole_board_puts_it(
    tmp_path: Path, corpus: Path, chosen: str
) -> None:
    video = corpus / "videos" / "aruco1_chessboard_original.avi"
    one, origins = _real_pads_config(tmp_path, corpus, split=False)
    two, _ = _real_pads_config(tmp_path, corpus, split=True, chosen=chosen)
    cfg_one, cfg_two = load_config(one), load_config(two)
    n = 60
    whole = list(itertools.islice(replay(cfg_one, VideoFileSource(video)), n))
    pads = list(itertools.islice(replay(cfg_two, VideoFileSource(video)), n))
    chosen_ids = cfg_two.pad_set.pad(chosen).board.ids  # type: ignore[union-attr]
    compared = errors = 0
    rel = []
    for a, b in zip(whole, pads, strict=True):
        assert b.pad == chosen
        if b.target is not None:
            assert set(b.target.marker_ids) <= chosen_ids
        assert not set(b.other_pad_ids) & chosen_ids
        if a.pose is None or b.target is None or len(b.target.marker_ids) < 3:
            continue
        r, _ = cv2.Rodrigues(a.pose.rvec)
        expect = r @ origins[chosen] + a.pose.tvec_m  # the chosen pad's centre, by the whole board
        err = float(np.linalg.norm(b.pose.tvec_m - expect))  # type: ignore[union-attr]
        rel.append(err / float(np.linalg.norm(expect)))
        compared += 1
        errors += bool(b.other_pad_ids)
    assert compared >= 30, compared
    # The other pad was in view (and ignored) in most of those frames.
    assert errors >= compared // 2
    # Half a board fitted alone agrees with the whole board to within a few tenths of a percent
    # of the range (a pose from fewer markers, on a real lens).
    assert float(np.median(rel)) < 0.005, np.median(rel)


def test_the_daemon_switches_pad_when_the_pad_file_changes(tmp_path: Path, flight720: Path) -> None:
    """The daemon as a real process, a recorded flight over the nested pad ("board"), a second pad
    ("dock", ids 40-41) not in view: LANDING_TARGETs flow; the pad file says "dock" and they stop
    (its pad is nowhere in the picture, the board's markers are now another pad's); it says "board"
    again and they come back. Each switch is logged once."""
    import signal

    from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
    from tests.service_util import start_daemon, wait_for, write_config

    pad_file = tmp_path / "pad"
    extra = (f'[landing]\npad_file = "{pad_file}"\n[[landing.pads]]\nname = "dock"\n'
             "[[landing.pads.markers]]\nid = 40\ncenter_m = [0.0, 0.0]\nsize_m = 0.3\n"
             "[[landing.pads.markers]]\nid = 41\ncenter_m = [0.4, 0.0]\nsize_m = 0.2\n")  # fmt: skip
    (tmp_path / "dev").mkdir()
    sim = MavlinkSimAutopilot("ardupilot", "pty", device_dir=tmp_path / "dev")
    sim.start()
    config = write_config(tmp_path, flight720, sim.url, extra, loop=True)
    log = tmp_path / "daemon.log"
    proc = start_daemon(config, {}, log)
    try:
        assert wait_for(lambda: len(sim.messages("LANDING_TARGET")) >= 20, 30.0), log.read_text()
        pad_file.write_text("dock\n")
        assert wait_for(lambda: "to 'dock'" in log.read_text(), 10.0), log.read_text()
        time.sleep(0.5)
        n = len(sim.messages("LANDING_TARGET"))
        time.sleep(1.5)
        assert len(sim.messages("LANDING_TARGET")) == n, "no LANDING_TARGET while the chosen pad is not in view"
        pad_file.write_text("board")
        assert wait_for(lambda: len(sim.messages("LANDING_TARGET")) >= n + 10, 10.0), log.read_text()
        # The same switch by MAVLink: MAV_CMD_USER_1 to our component, pad number 2 ("dock").
        with sim._lock:
            sim._send(sim._mav.command_long_encode(1, 191, 31010, 0, 2.0, 0, 0, 0, 0, 0, 0))
        assert wait_for(lambda: "to 'dock' (from MAV_CMD_USER_1" in log.read_text(), 10.0), log.read_text()
        assert wait_for(lambda: any(r.msg.command == 31010 and r.msg.result == 0 for r in sim.messages("COMMAND_ACK")),
                        5.0)  # fmt: skip
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.close()
    text = log.read_text()
    assert text.count("landing pad switched from 'board' to 'dock'") == 2  # the file, then the command
    assert text.count("landing pad switched from 'dock' to 'board'") == 1
    assert "Traceback" not in text


def test_the_pad_command_over_udp_switches_and_acks(tmp_path: Path) -> None:
    """MAV_CMD_USER_1 to our component, param1 = the pad's number, from the other end of a real
    UDP link: ACCEPTED and switched; a number naming no pad DENIED; one for another component
    not answered."""
    from landing_target.clock import ManualClock
    from landing_target.config.model import MavlinkConfig
    from landing_target.mavlink.pad_command import MAV_CMD_USER_1
    from landing_target.mavlink.sender import open_sender
    from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot

    cfg = load_config(write(tmp_path, TWO))
    sel = PadSelector(cfg.pad_set)
    ms = 1_000_000
    clock = ManualClock(10_000 * ms)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock)
        sender.attach_pads(sel)

        def spin(n: int = 100) -> None:
            for _ in range(n):
                clock.advance(5 * ms)
                sim.step()
                sender.poll()

        spin(300)  # heartbeats both ways: the link is up
        for target_comp, number in ((191, 1.0), (191, 7.0), (190, 2.0), (191, 2.0)):
            sim._send(sim._mav.command_long_encode(1, target_comp, MAV_CMD_USER_1, 0, number, 0, 0, 0, 0, 0, 0))
            spin()
        acks = [(r.msg.command, r.msg.result) for r in sim.messages("COMMAND_ACK") if r.msg.command == MAV_CMD_USER_1]
        assert acks == [(MAV_CMD_USER_1, 0), (MAV_CMD_USER_1, 2), (MAV_CMD_USER_1, 0)]
        assert sel.current.name == "dock"  # pad 2 ([[landing.pads]]'s first), after home (pad 1)
        assert sel.switches == 2
        sender.close()


# -- the SITL bridge with two pads: its plumbing, against the scripted ArduCopter-like peer ------


def _netns_works() -> bool:
    import shutil

    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "--user", "--map-root-user", "--net", "true"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.skipif(not _netns_works(), reason="unprivileged network namespaces are not available here")
def test_the_sitl_bridge_renders_both_pads_and_counts_the_other(tmp_path: Path) -> None:
    """sitl/bridge_two_pads.toml flown against tests/sitl_peer.py playing ArduCopter (a real
    process over real TCP in the bridge's namespace; it descends straight down over the takeoff
    point, where alpha lies, and flies nothing sideways): alpha's markers are seen and ignored,
    the few LANDING_TARGETs sent are bravo's, and the JSON line says where the touchdown was from
    each pad. The real flight: docs/landing.md, "Measured"."""
    import json

    root = Path(__file__).resolve().parents[1]
    bin_dir = tmp_path / "build" / "bin"
    bin_dir.mkdir(parents=True)
    copter = bin_dir / "arducopter"
    copter.write_text(f"#!{sys.executable}\n" + (root / "tests" / "sitl_peer.py").read_text())
    copter.chmod(0o755)
    (bin_dir / "peer.json").write_text("{}")
    out = subprocess.run(
        [sys.executable, "-m", "landing_target", "sim", "--scenario", str(root / "sitl" / "bridge_two_pads.toml"),
         "--ardupilot-sitl", str(copter), "--json"],
        capture_output=True, text=True, timeout=120, cwd=root,
    )  # fmt: skip
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["landed"] is True
    assert r["other_pads_m"] == {"alpha": 0.0}  # it came down on alpha: the peer does not fly sideways
    assert r["touchdown_error_m"] == pytest.approx(4.0, abs=0.01)
    assert r["other_pad_ids_seen"] > 50  # alpha filled the picture all the way down
    assert r["messages_sent"] <= r["frames_with_target"] < 10  # only while bravo was in view

"""OpenCV's thread policy (vision/threads.py): one default, declared once, applied when the
pipeline builds its detector, and with it a search runs on the calling thread alone (no worker
burns CPU beside it); a pool of two, for contrast, is seen doing part of the work."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import cv2
import pytest

from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.config.model import DetectorConfig
from landing_target.pipeline import Pipeline
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.types import Frame
from landing_target.vision.detect_opencv import baseline_detector
from landing_target.vision.threads import apply_thread_policy

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _restore_policy() -> Iterator[None]:
    yield
    apply_thread_policy(DetectorConfig().threads)


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory) -> list[Frame]:
    out = tmp_path_factory.mktemp("threads") / "rec"
    write_descent(load_config(ROOT / "configs" / "nested_pad.toml"),
                  DescentSpec(start_alt_m=8.0, end_alt_m=6.0, frames=3, seed=4), out)  # fmt: skip
    return list(RecordingSource(out))


def _other_threads_share(threads: int, frames: list[Frame]) -> float:
    """CPU the process spent on threads other than the caller's during full-frame searches, as
    a fraction of the caller's own."""
    config = load_config(ROOT / "configs" / "nested_pad.toml")
    apply_thread_policy(threads)
    det = baseline_detector(config.board)
    det.detectMarkers(frames[0].image)
    caller = other = 0
    for _ in range(3):
        for f in frames:
            p0, t0 = time.process_time_ns(), time.thread_time_ns()
            det.detectMarkers(f.image)
            t1, p1 = time.thread_time_ns(), time.process_time_ns()
            caller += t1 - t0
            other += (p1 - p0) - (t1 - t0)
    return other / caller


def test_the_default_is_declared_once_and_applied_by_the_pipeline(frames: list[Frame]) -> None:
    config = load_config(ROOT / "configs" / "nested_pad.toml")  # no [detector] threads: the default
    assert config.detector.threads == DetectorConfig().threads == 1
    apply_thread_policy(4)
    Pipeline(config).process(frames[0])
    assert cv2.getNumThreads() == 1
    Pipeline(replace(config, detector=replace(config.detector, threads=2))).process(frames[0])
    assert cv2.getNumThreads() == 2


def test_with_the_default_no_worker_burns_cpu_beside_the_caller(frames: list[Frame]) -> None:
    alone = _other_threads_share(DetectorConfig().threads, frames)
    assert alone < 0.02, alone
    pooled = _other_threads_share(2, frames)
    assert pooled > 0.05, pooled  # the measurement does see workers when there are some


def test_a_thread_count_out_of_range_is_one_clear_line(tmp_path: Path) -> None:
    head = '[detector]\nbackend = "opencv"'
    text = (ROOT / "configs" / "nested_pad.toml").read_text().replace(head, head + "\nthreads = -1")
    assert "threads = -1" in text
    (tmp_path / "camera_1280x720.yaml").write_bytes((ROOT / "configs" / "camera_1280x720.yaml").read_bytes())
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    from landing_target.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        load_config(bad)
    message = str(err.value)
    assert "threads" in message and "-1" in message and "\n" not in message, message

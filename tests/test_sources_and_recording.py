"""Frame sources over real files: image folders, an OpenCV video file, the recording format."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.camera.recording import RecordingWriter, read_frame_entries, read_metadata
from landing_target.camera.sources import (
    ImageFolderSource,
    RecordingSource,
    VideoFileSource,
    natural_key,
    open_recorded_source,
)
from landing_target.errors import InputError
from landing_target.types import Frame


def test_natural_sort() -> None:
    names = ["img10.png", "img2.png", "img1.png", "IMG3.png"]
    assert sorted(names, key=natural_key) == ["img1.png", "img2.png", "IMG3.png", "img10.png"]


def test_image_folder_is_gray_naturally_sorted_and_spaced_by_fps(tmp_path: Path) -> None:
    for i in (10, 2, 1):
        img = np.full((20, 30, 3), i * 10, dtype=np.uint8)
        cv2.imwrite(str(tmp_path / f"f{i}.png"), img)
    (tmp_path / "notes.txt").write_text("not an image")
    src = open_recorded_source(tmp_path, fps=20.0)
    assert isinstance(src, ImageFolderSource)
    frames = list(src)
    assert [int(f.image[0, 0]) for f in frames] == [10, 20, 100]
    assert [f.t_capture_ns for f in frames] == [0, 50_000_000, 100_000_000]
    assert frames[0].image.ndim == 2 and frames[0].image.dtype == np.uint8


def test_video_file_source_decodes_every_frame(tmp_path: Path) -> None:
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    assert w.isOpened()
    for i in range(7):
        w.write(np.full((48, 64, 3), 30 * i, dtype=np.uint8))
    w.release()
    src = open_recorded_source(path)
    assert isinstance(src, VideoFileSource) and src.fps == pytest.approx(25.0)
    frames = list(src)
    assert len(frames) == 7 and frames[3].t_capture_ns == 120_000_000
    assert abs(int(frames[3].image.mean()) - 90) <= 3


def test_recording_round_trip_and_truncated_last_row(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    with RecordingWriter(rec, {"source": "test", "fps": 30.0}, with_truth=True) as w:
        for i in range(3):
            img = np.full((10, 12), 40 * i, dtype=np.uint8)
            w.write_frame(Frame(img, 1_000 + i * 33_000_000, i), (np.zeros(3), np.array([0, 0, 1.0 + i])))
    assert read_metadata(rec)["format"] == "landing-target-recording"
    src = RecordingSource(rec)
    frames = list(src)
    assert [f.t_capture_ns for f in frames] == [1_000, 33_001_000, 66_001_000]
    assert int(frames[2].image[0, 0]) == 80
    # A power cut mid-row: the partial row is dropped, the rest still reads.
    with (rec / "frames.csv").open("a") as fh:
        fh.write("3,99000")
    assert len(read_frame_entries(rec)) == 3


def test_bad_inputs_are_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        open_recorded_source(tmp_path / "missing")
    (tmp_path / "x.bin").write_bytes(b"\0")
    with pytest.raises(InputError, match="not a recording"):
        open_recorded_source(tmp_path / "x.bin")
    (tmp_path / "junk.avi").write_bytes(b"this is no video")
    with pytest.raises(InputError, match="cannot open"):
        open_recorded_source(tmp_path / "junk.avi")

"""Frame sources: where frames come from, behind one small interface.

Recorded sources here (an image folder, a video file, a recording folder); live cameras build
on the same interface. Every source delivers grayscale frames stamped with their capture time
on the monotonic clock (for recorded media, the recorded time or ``seq / fps``).
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from landing_target.camera import recording
from landing_target.errors import InputError
from landing_target.types import Frame

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".webm", ".mjpeg", ".mjpg", ".m4v", ".mpg", ".mpeg")


class FrameSource(Protocol):
    """An iterable of frames that can be closed. ``fps`` is the nominal rate, if known."""

    name: str
    fps: float | None

    def __iter__(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...


def natural_key(name: str) -> list[object]:
    """Sort key putting ``img2`` before ``img10``."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


def decode_gray(data: bytes, origin: str) -> np.ndarray:
    """Decode image bytes straight to 8-bit grayscale (no colour conversion pass)."""
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"{origin}: not a readable image")
    return np.asarray(img, dtype=np.uint8)


def read_gray(path: Path) -> tuple[np.ndarray, bytes]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
    return decode_gray(data, str(path)), data


class ImageFolderSource:
    """Every image in a folder, in natural sort order, spaced ``1/fps`` apart."""

    def __init__(self, folder: Path, fps: float = 30.0) -> None:
        self.name = str(folder)
        self.fps: float | None = fps
        self.files = sorted(
            (p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=lambda p: natural_key(p.name)
        )
        if not self.files:
            raise InputError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        self.decode_ns = 0

    def __iter__(self) -> Iterator[Frame]:
        period_ns = round(1e9 / (self.fps or 30.0))
        for seq, path in enumerate(self.files):
            t0 = time.perf_counter_ns()
            image, data = read_gray(path)
            self.decode_ns = time.perf_counter_ns() - t0
            ext = path.suffix.lower() if path.suffix.lower() in (".jpg", ".jpeg", ".png") else None
            yield Frame(image, seq * period_ns, seq, data if ext else None, ext)

    def close(self) -> None:
        pass


class VideoFileSource:
    """Any video file OpenCV reads; frames are converted to gray as they are decoded."""

    def __init__(self, path: Path, fps: float | None = None) -> None:
        self.name = str(path)
        self._path = path
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise InputError(f"{path}: OpenCV cannot open this video")
        native = cap.get(cv2.CAP_PROP_FPS)
        cap.release()
        self.fps: float | None = fps or (native if native and native > 0 else 30.0)
        self.decode_ns = 0

    def __iter__(self) -> Iterator[Frame]:
        cap = cv2.VideoCapture(str(self._path))
        period_ns = round(1e9 / (self.fps or 30.0))
        try:
            seq = 0
            while True:
                t0 = time.perf_counter_ns()
                ok, bgr = cap.read()
                if not ok:
                    break
                gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if bgr.ndim == 3 else bgr
                self.decode_ns = time.perf_counter_ns() - t0
                yield Frame(np.ascontiguousarray(gray, dtype=np.uint8), seq * period_ns, seq)
                seq += 1
        finally:
            cap.release()

    def close(self) -> None:
        pass


class RecordingSource:
    """A recording folder (see :mod:`landing_target.camera.recording`)."""

    def __init__(self, folder: Path) -> None:
        self.name = str(folder)
        self.folder = folder
        self.metadata = recording.read_metadata(folder)
        self.entries = recording.read_frame_entries(folder)
        fps = self.metadata.get("fps")
        self.fps: float | None = float(fps) if isinstance(fps, int | float) and fps > 0 else None
        self.decode_ns = 0

    def __iter__(self) -> Iterator[Frame]:
        for entry in self.entries:
            t0 = time.perf_counter_ns()
            image, data = read_gray(entry.path)
            self.decode_ns = time.perf_counter_ns() - t0
            ext = entry.path.suffix.lower()
            yield Frame(image, entry.t_capture_ns, entry.frame, data, ext)

    def close(self) -> None:
        pass


def open_recorded_source(path: Path, fps: float | None = None) -> ImageFolderSource | VideoFileSource | RecordingSource:
    """Pick the source for a path: recording folder, image folder, video file or single image."""
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        if recording.is_recording(path):
            return RecordingSource(path)
        return ImageFolderSource(path, fps or 30.0)
    if path.suffix.lower() in VIDEO_SUFFIXES:
        return VideoFileSource(path, fps)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        src = ImageFolderSource(path.parent, fps or 30.0)
        src.files = [path]
        src.name = str(path)
        return src
    raise InputError(f"{path}: not a recording, image folder, image or video file ({', '.join(VIDEO_SUFFIXES)})")

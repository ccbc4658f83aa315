"""The detector interface and the one place that chooses a backend.

A detector turns a grayscale image into marker detections: ids and pixel corners only (no
geometry, no camera model), as AprilTag's detector does. Pose is a separate, pure step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.model.detector import DetectorConfig, NativeSettings, OpenCvSettings
from landing_target.model.logo import LogoSpec
from landing_target.types import ImageU8, LogoDetection, MarkerDetection
from landing_target.vision.threads import apply_thread_policy


class Detector(Protocol):
    """Finds markers in a grayscale image."""

    name: str

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        """All markers of the dictionary found in ``image``, sorted by id."""
        ...

    def reset(self) -> None:
        """Forget any frame-to-frame state (the next frame is searched in full)."""
        ...


@dataclass(frozen=True)
class Backend:
    """A detector backend: its own settings dataclass (the field of
    :class:`~landing_target.model.detector.DetectorConfig` named after the backend) and how to
    build it. The backend's module is imported only when it is built."""

    settings: type
    build: Callable[[DetectorConfig, BoardSpec, CameraModel | None], Detector]


def _opencv(config: DetectorConfig, board: BoardSpec, camera: CameraModel | None) -> Detector:
    from landing_target.vision.detect_opencv import OpenCvDetector

    return OpenCvDetector(config, board, camera)


def _native(config: DetectorConfig, board: BoardSpec, camera: CameraModel | None) -> Detector:
    from landing_target.vision.native import NativeDetector

    return NativeDetector(config, board, camera)


# The one place a backend is chosen: its name, as ``[detector] backend`` gives it.
BACKENDS: dict[str, Backend] = {
    "opencv": Backend(OpenCvSettings, _opencv),
    "native": Backend(NativeSettings, _native),
}


def make_detector(config: DetectorConfig, board: BoardSpec, camera: CameraModel | None = None) -> Detector:
    """Build the configured backend once (dictionaries and parameters are reused per frame)."""
    backend = BACKENDS.get(config.backend)
    if backend is None:
        raise ValueError(f"unknown detector backend {config.backend!r}")
    apply_thread_policy(config.threads)
    return backend.build(config, board, camera)


class LogoFinder(Protocol):
    """Finds a pad's logo in a grayscale image: pixels only (see vision/logo_detect.py)."""

    name: str

    def detect(self, image: ImageU8) -> tuple[LogoDetection, ...]:
        """Every instance of the logo found, best first."""
        ...

    def reset(self) -> None: ...


def make_logo_detector(logo: LogoSpec) -> LogoFinder:
    """The logo detector for a board's ``[board.logo]`` (built from its artwork only)."""
    from landing_target.vision.logo_detect import LogoDetector

    return LogoDetector(logo.artwork, logo.symmetry)

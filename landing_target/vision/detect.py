"""The detector interface and the one place that chooses a backend.

A detector turns a grayscale image into marker detections: ids and pixel corners only (no
geometry, no camera model), as AprilTag's detector does. Pose is a separate, pure step.
"""

from __future__ import annotations

from typing import Protocol

from landing_target.config.model import DetectorConfig
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.model.logo import LogoSpec
from landing_target.types import ImageU8, LogoDetection, MarkerDetection


class Detector(Protocol):
    """Finds markers in a grayscale image."""

    name: str

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        """All markers of the dictionary found in ``image``, sorted by id."""
        ...

    def reset(self) -> None:
        """Forget any frame-to-frame state (the next frame is searched in full)."""
        ...


def make_detector(config: DetectorConfig, board: BoardSpec, camera: CameraModel | None = None) -> Detector:
    """Build the configured backend once (dictionaries and parameters are reused per frame),
    under the configured OpenCV thread policy (:mod:`.threads`)."""
    from landing_target.vision.threads import apply_thread_policy

    apply_thread_policy(config.threads)
    if config.backend == "opencv":
        from landing_target.vision.detect_opencv import OpenCvDetector

        return OpenCvDetector(config, board, camera)
    if config.backend == "native":
        from landing_target.vision.native import NativeDetector  # type: ignore[import-not-found,unused-ignore]

        detector: Detector = NativeDetector(config, board, camera)
        return detector
    raise ValueError(f"unknown detector backend {config.backend!r}")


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

"""The detector's settings (``[detector]``): what both backends share and each backend's own
settings dataclass, registered with its backend in :data:`landing_target.vision.detect.BACKENDS`.

They sit in the lowest layer because both the loader (config/, which reads and checks them) and
the backends (vision/, which run with them) need them, and vision never imports config.
:mod:`landing_target.config.model` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

CornerRefinement = Literal["none", "subpix", "contour", "apriltag", "lines"]
NativeRefinement = Literal["lines", "subpix", "none"]


@dataclass(frozen=True)
class OpenCvSettings:
    """Settings of the ``opencv`` backend (cv2.aruco; landing_target/vision/detect_opencv.py),
    read from ``[detector]`` and ``[detector.opencv]``; registered with the backend in
    :data:`landing_target.vision.detect.BACKENDS`.

    * ``corner_refinement``: "lines" (edge-line fit), or one of cv2.aruco's ("subpix",
      "contour", "apriltag", "none").
    * ``opencv_params``: raw ``cv2.aruco.DetectorParameters`` overrides (``[detector.opencv]``),
      applied after the tuned defaults.
    * ``track_corners`` (with ``lines`` refinement): while tracking, first fit and confirm the
      markers found last frame where they are predicted to be, and search only when one is not
      confirmed (see :mod:`landing_target.vision.tracking`).
    * ``max_refine_shift_px``: how far the edge fit may move a full-resolution contour corner
      before the contour corner is kept instead (a fit that moves further may have locked onto
      a neighbour or glare). OpenCV's contour lies inside a blurred marker's edge, by 1.5-3 px
      on soft lenses: there 3.0 is more accurate (``benchmarks/corpus_geometry.py``).
    """

    corner_refinement: CornerRefinement = "lines"
    opencv_params: tuple[tuple[str, float | int | bool], ...] = ()
    track_corners: bool = True
    max_refine_shift_px: float = 1.5


@dataclass(frozen=True)
class NativeSettings:
    """Settings of the ``native`` backend (``[detector.native]``); see landing_target/vision/native;
    registered with the backend in :data:`landing_target.vision.detect.BACKENDS`.

    * ``blur_sigma_px``: Gaussian blur before thresholding (0 = off).
    * ``window_cells``: adaptive-threshold window, in cells of the smallest expected marker.
    * ``min_border_contrast``: least grey-level step from the quiet zone to the black border.
    * ``min_side_ratio``: shortest over longest side of a candidate quad.
    * ``error_correction_rate``: fraction of the dictionary's correction distance used.
    * ``refine``: corner refinement ("lines": edge line fit, "subpix": cornerSubPix, "none").
    * ``board_ids_only``: decode against the board's ids only.
    * ``roi_margin``: the tracking window's margin around the predicted board, as a fraction
      of its size (plus the board's image motion and 16 px).
    * ``max_decimation``: the coarsest decimation of a search (a power of two).
    * ``track_corners``: while tracking, first measure the board's image translation since the
      last frame, fit the edges at the corners predicted from it and confirm each marker's id
      there (no threshold, contours or search); the window is searched only when a marker found
      last frame, or one that should certainly be seen, is not confirmed.

    Tracking and decimation are switched by the detector-wide keys (``track_roi``,
    ``full_search_interval``, ``decimate``, ``decimated_min_side_px``), as for the OpenCV
    backend: the native backend searches a window around the board predicted from the previous
    frame, searches a decimated image when every marker expected is at least
    ``decimated_min_side_px`` after decimation, and its full-frame search is a pyramid (one pass
    per decimation level) when ``decimate`` is on.
    """

    blur_sigma_px: float = 0.7
    window_cells: float = 3.0
    min_border_contrast: float = 8.0
    min_side_ratio: float = 0.2
    error_correction_rate: float = 0.6
    refine: NativeRefinement = "lines"
    board_ids_only: bool = True
    roi_margin: float = 0.2
    max_decimation: int = 4
    track_corners: bool = True


NativeConfig = NativeSettings  # the name it had before each backend had its own settings


@dataclass(frozen=True)
class DetectorConfig:
    """Marker detection settings: the backend, what both backends share, and each backend's own
    settings (``opencv``, ``native``: one dataclass per backend, registered with it in
    :data:`landing_target.vision.detect.BACKENDS`). Every default is declared here once; the
    loader reads them from these classes.

    Board-aware speed-ups (a general-purpose detector cannot make them):
    ``track_roi`` searches only around where the board was in the previous frame, with a
    full-frame search every ``full_search_interval`` frames and whenever the board is lost (or a
    scan of the whole frame reads a marker the tracked paths did not report);
    ``decimate`` searches a downscaled image when the markers seen last were large (the smallest
    stays at least ``decimated_min_side_px`` after scaling). Corners are always refined at full
    resolution. ``min_marker_side_px``: smaller candidates are not considered;
    ``adaptive_window_px``: the thresholding windows of a full-resolution full search.
    ``threads``: OpenCV's threads for the whole process (``cv2.setNumThreads``; 0 or 1: no
    workers, everything on the calling thread), applied when a detector is built
    (``vision/threads.py``, which says why this default).
    """

    backend: Literal["opencv", "native"] = "opencv"
    min_marker_side_px: float = 6.0
    adaptive_window_px: tuple[int, ...] = (3, 13, 23)
    track_roi: bool = True
    full_search_interval: int = 15
    decimate: bool = True
    decimated_min_side_px: float = 24.0
    opencv: OpenCvSettings = field(default_factory=OpenCvSettings)
    native: NativeSettings = field(default_factory=NativeSettings)
    threads: int = 1

"""ChArUco camera calibration: views in, a calibration file out, with feedback on the way.

Each frame goes through :meth:`CalibrationSession.offer`, which keeps it only when it adds
something: enough ChArUco corners, sharp enough (the blur is estimated from the steepest edges
in the board's region) and not a near-copy of a view already kept (the same corners within a
small fraction of the image diagonal). :func:`coverage` says which image regions and which tilts
still lack views, the two things that make intrinsics (principal point, distortion) observable.
:func:`calibrate_views` runs ``cv2.calibrateCameraExtended`` (OpenCV's 5-coefficient pinhole
model), drops views whose error is far above the rest, and reports RMS and per-view errors.
:func:`calibration_frames` gives the frames to offer: a live camera opened through the same
sources as the daemon (:mod:`landing_target.camera.live`), or a video file or image folder.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.camera.live import (
    DRIVERS,
    CorruptFrame,
    SourceDriver,
    SourceEnded,
    SourceOptions,
    open_live_source,
    parse_source,
)
from landing_target.camera.sources import open_recorded_source
from landing_target.clock import Clock, SystemClock
from landing_target.model.camera import CameraModel
from landing_target.pads.charuco import CharucoSpec, make_board
from landing_target.types import FloatArray, ImageU8

log = logging.getLogger(__name__)

REGION_NAMES = (
    ("top-left", "top", "top-right"),
    ("left", "centre", "right"),
    ("bottom-left", "bottom", "bottom-right"),
)
TILT_BINS = ("frontal", "tilted left", "tilted right", "tilted up", "tilted down")


IntArray = npt.NDArray[np.int32]


@dataclass(frozen=True)
class CharucoView:
    """The ChArUco corners found in one frame (``ids`` index the board's chessboard corners)."""

    name: str
    corners_px: FloatArray  # N x 2
    ids: IntArray
    blur_sigma_px: float


@dataclass(frozen=True)
class Offer:
    """What happened to one offered frame."""

    accepted: bool
    reason: str  # "ok" or why it was rejected
    n_corners: int
    blur_sigma_px: float


@dataclass(frozen=True)
class Coverage:
    """Corners per 3x3 image region and views per tilt bin, with what is still missing."""

    region_corners: tuple[tuple[int, ...], ...]
    tilt_views: tuple[tuple[str, int], ...]
    missing_regions: tuple[str, ...]
    missing_tilts: tuple[str, ...]

    @property
    def complete(self) -> bool:
        return not self.missing_regions and not self.missing_tilts

    def summary(self) -> str:
        if self.complete:
            return "coverage complete: every image region and tilt has views"
        parts = []
        if self.missing_regions:
            parts.append("regions needing views: " + ", ".join(self.missing_regions))
        if self.missing_tilts:
            parts.append("tilts needing views (about 20-45 deg): " + ", ".join(self.missing_tilts))
        return "; ".join(parts)


@dataclass(frozen=True)
class CalibrationResult:
    model: CameraModel
    rms_px: float
    per_view_rms_px: tuple[tuple[str, float], ...]
    dropped: tuple[tuple[str, float], ...]  # views dropped as outliers, with their error
    coverage: Coverage
    # One standard deviation of fx, fy, cx, cy (px) as OpenCV estimates it from the fit.
    std_fx_fy_cx_cy_px: tuple[float, float, float, float] = (math.nan,) * 4


def estimate_blur_sigma_px(image: ImageU8, corners_px: FloatArray) -> float:
    """Gaussian-equivalent blur (px) of the board region, from its steepest edges.

    For a step of contrast C blurred by a Gaussian of sigma s the steepest gradient is
    C / (s * sqrt(2 pi)); the board's black/white edges give C (the 2nd and 98th percentiles)
    and the gradient (99.5th percentile, so noise and a few strong pixels do not decide).
    On rendered boards it reads about 15 % low for blurs of 1-2 px (0.89 for 1.0, 1.26 for 1.5),
    which is why the default limit is 1.2.
    """
    pts = np.asarray(corners_px, dtype=np.float64).reshape(-1, 2)
    x0, y0 = np.floor(pts.min(axis=0)).astype(int) - 4
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + 5
    h, w = image.shape
    roi = image[max(y0, 0) : min(y1, h), max(x0, 0) : min(x1, w)].astype(np.float32)
    if roi.shape[0] < 8 or roi.shape[1] < 8:
        return math.inf
    smooth = cv2.GaussianBlur(roi, (0, 0), 0.7)  # tame sensor noise; accounted for below
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    grad = float(np.percentile(np.hypot(gx, gy), 99.5))
    lo, hi = np.percentile(roi, [2, 98])
    contrast = float(hi - lo)
    if grad <= 0 or contrast < 20:
        return math.inf
    sigma_total = contrast / (grad * math.sqrt(2 * math.pi))
    # Remove the pre-smoothing (0.7) and the Sobel's own spread (~0.8) in quadrature.
    return math.sqrt(max(sigma_total**2 - 0.7**2 - 0.8**2, 0.0))


class CalibrationSession:
    """Collects ChArUco views for one board and one image size."""

    def __init__(
        self,
        spec: CharucoSpec,
        min_corners: int = 8,
        max_blur_px: float = 1.2,
        duplicate_frac: float = 0.015,
    ) -> None:
        self.spec = spec
        self.board = make_board(spec)
        params = cv2.aruco.CharucoParameters()
        params.minMarkers = 1
        self.detector = cv2.aruco.CharucoDetector(self.board, params)
        self.min_corners = min_corners
        self.max_blur_px = max_blur_px
        self.duplicate_frac = duplicate_frac
        self.views: list[CharucoView] = []
        self.size: tuple[int, int] | None = None
        self.rejected: dict[str, int] = {}

    def detect(self, image: ImageU8) -> tuple[FloatArray, IntArray] | None:
        corners, ids, _, _ = self.detector.detectBoard(image)
        if ids is None or corners is None or len(ids) == 0:
            return None
        return np.asarray(corners, dtype=np.float64).reshape(-1, 2), np.asarray(ids, dtype=np.int32).ravel()

    def offer(self, image: ImageU8, name: str) -> Offer:
        size = (int(image.shape[1]), int(image.shape[0]))
        if self.size is None:
            self.size = size
        elif size != self.size:
            return self._reject(f"frame is {size[0]}x{size[1]}, earlier ones {self.size[0]}x{self.size[1]}", 0)
        found = self.detect(image)
        if found is None:
            return self._reject("no ChArUco corners", 0)
        corners, ids = found
        if len(ids) < self.min_corners:
            return self._reject(f"only {len(ids)} corners (need {self.min_corners})", len(ids))
        if _collinear(self.board, ids):
            return self._reject("corners all on one line", len(ids))
        blur = estimate_blur_sigma_px(image, corners)
        if blur > self.max_blur_px:
            return self._reject(f"blurred (about {blur:.1f} px, limit {self.max_blur_px:g})", len(ids), blur)
        diag = math.hypot(*size)
        for v in self.views:
            common, ia, ib = np.intersect1d(ids, v.ids, return_indices=True)
            if len(common) >= 0.7 * max(len(ids), len(v.ids)):
                shift = float(np.median(np.linalg.norm(corners[ia] - v.corners_px[ib], axis=1)))
                if shift < self.duplicate_frac * diag:
                    return self._reject(f"duplicate of {v.name} (moved {shift:.1f} px)", len(ids), blur)
        self.views.append(CharucoView(name, corners, ids, blur))
        return Offer(True, "ok", len(ids), blur)

    def _reject(self, reason: str, n: int, blur: float = math.nan) -> Offer:
        key = reason.split(" (")[0].split(" of ")[0]
        self.rejected[key] = self.rejected.get(key, 0) + 1
        return Offer(False, reason, n, blur)

    def coverage(self, model: CameraModel | None = None) -> Coverage:
        assert self.size is not None or not self.views
        size = self.size or (0, 0)
        return coverage(self.board, self.views, size, model)

    def calibrate(self, views: Sequence[CharucoView] | None = None) -> CalibrationResult:
        assert self.size is not None
        return calibrate_views(self.board, list(self.views if views is None else views), self.size)


def _collinear(board: object, ids: IntArray) -> bool:
    pts = np.asarray(board.getChessboardCorners(), dtype=np.float64)[ids][:, :2]  # type: ignore[attr-defined]
    c = pts - pts.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    return bool(sv[-1] < 1e-6 * max(sv[0], 1e-12) or sv[-1] < 0.5 * float(board.getSquareLength()))  # type: ignore[attr-defined]


def _guess_model(size: tuple[int, int]) -> CameraModel:
    # Before calibrating: a typical field of view (~60 deg), centred principal point.
    f = 0.9 * max(size)
    k = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1.0]])
    return CameraModel(k, np.zeros(5), size[0], size[1])


def view_tilt(board: object, view: CharucoView, model: CameraModel) -> tuple[float, str]:
    """Tilt of the board from facing the camera (deg) and its bin name."""
    obj = np.asarray(board.getChessboardCorners(), dtype=np.float64)[view.ids]  # type: ignore[attr-defined]
    ok, rvec, _ = cv2.solvePnP(obj, view.corners_px.reshape(-1, 1, 2), model.camera_matrix, model.dist_coeffs)
    if not ok:
        return math.nan, "frontal"
    r, _ = cv2.Rodrigues(rvec)
    n = r[:, 2]  # board normal in the camera frame
    tilt = math.degrees(math.acos(min(1.0, abs(float(n[2])))))
    if tilt < 15.0:
        return tilt, "frontal"
    nx, ny = float(n[0]) * np.sign(n[2]), float(n[1]) * np.sign(n[2])
    if abs(nx) >= abs(ny):
        return tilt, "tilted left" if nx > 0 else "tilted right"
    return tilt, "tilted up" if ny > 0 else "tilted down"


def coverage(
    board: object, views: Sequence[CharucoView], size: tuple[int, int], model: CameraModel | None = None
) -> Coverage:
    """Which 3x3 image regions have corners and which tilt directions have views.

    A region needs corners from at least two views; each tilt bin needs two views, tilted ones
    at least 20 degrees (the tilt is judged with ``model`` or, before calibrating, a typical lens).
    """
    regions = np.zeros((3, 3), dtype=int)
    region_views = np.zeros((3, 3), dtype=int)
    tilts = dict.fromkeys(TILT_BINS, 0)
    if size[0] > 0:
        m = model or _guess_model(size)
        for v in views:
            col = np.clip((v.corners_px[:, 0] * 3 // size[0]).astype(int), 0, 2)
            row = np.clip((v.corners_px[:, 1] * 3 // size[1]).astype(int), 0, 2)
            seen = np.zeros((3, 3), dtype=bool)
            for r, c in zip(row, col, strict=True):
                regions[r, c] += 1
                seen[r, c] = True
            region_views += seen
            tilt, name = view_tilt(board, v, m)
            if name == "frontal" or tilt >= 20.0:
                tilts[name] += 1
    missing_regions = tuple(REGION_NAMES[r][c] for r in range(3) for c in range(3) if region_views[r, c] < 2)
    missing_tilts = tuple(name for name, n in tilts.items() if n < 2)
    return Coverage(
        tuple(tuple(int(v) for v in row) for row in regions),
        tuple(tilts.items()),
        missing_regions,
        missing_tilts,
    )


def _points(
    board: object, views: Sequence[CharucoView]
) -> tuple[list[npt.NDArray[np.float32]], list[npt.NDArray[np.float32]]]:
    obj_all = np.asarray(board.getChessboardCorners(), dtype=np.float32)  # type: ignore[attr-defined]
    obj = [obj_all[v.ids].reshape(-1, 1, 3) for v in views]
    img = [v.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    return obj, img


def calibrate_views(
    board: object, views: list[CharucoView], size: tuple[int, int], outlier_factor: float = 3.0
) -> CalibrationResult:
    """Calibrate; views whose error exceeds ``outlier_factor`` x the median (and 0.5 px) are
    dropped once and the calibration repeated."""
    if len(views) < 4:
        raise ValueError(f"{len(views)} usable views; calibration needs at least 4 (ten or more is better)")
    dropped: list[tuple[str, float]] = []
    for _ in range(2):
        obj, img = _points(board, views)
        flags = 0
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        rms, k, d, _, _, std_intr, _, per_view = cv2.calibrateCameraExtended(
            obj, img, size, np.zeros((3, 3)), np.zeros(5), flags=flags, criteria=crit
        )
        errs = np.asarray(per_view, dtype=np.float64).ravel()
        limit = max(outlier_factor * float(np.median(errs)), 0.5)
        bad = [i for i, e in enumerate(errs) if e > limit]
        if not bad or dropped or len(views) - len(bad) < 4:
            break
        dropped = [(views[i].name, float(errs[i])) for i in bad]
        log.info("dropping %d outlier views: %s", len(bad), dropped)
        views = [v for i, v in enumerate(views) if i not in bad]
    model = CameraModel(
        np.asarray(k, dtype=np.float64), np.asarray(d, dtype=np.float64).ravel(), size[0], size[1], "pinhole"
    )
    return CalibrationResult(
        model,
        float(rms),
        tuple((v.name, float(e)) for v, e in zip(views, errs, strict=True)),
        tuple(dropped),
        coverage(board, views, size, model),
        tuple(float(v) for v in np.asarray(std_intr, dtype=np.float64).ravel()[:4]),  # type: ignore[arg-type]
    )


def reprojection_rms_px(board: object, model: CameraModel, views: Sequence[CharucoView]) -> float:
    """RMS reprojection error over views *not* used to calibrate: only each view's pose is fit,
    so this measures how well the intrinsics and distortion generalise."""
    sq = 0.0
    n = 0
    obj, img = _points(board, views)
    for o, i in zip(obj, img, strict=True):
        ok, rvec, tvec = cv2.solvePnP(o, i, model.camera_matrix, model.dist_coeffs, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(o, i, model.camera_matrix, model.dist_coeffs, rvec, tvec)
        proj, _ = cv2.projectPoints(o, rvec, tvec, model.camera_matrix, model.dist_coeffs)
        e = proj.reshape(-1, 2) - i.reshape(-1, 2)
        sq += float(np.sum(e * e))
        n += len(e)
    return math.sqrt(sq / n) if n else math.nan


def is_live(source: str, drivers: Sequence[SourceDriver] = DRIVERS) -> bool:
    """Whether ``source`` names a camera (anything but a video file, image or folder)."""
    return parse_source(source, Path.cwd(), drivers).kind != "recorded"


def calibration_frames(
    source: str,
    every: int = 0,
    duration_s: float = 300.0,
    options: SourceOptions | None = None,
    drivers: Sequence[SourceDriver] = DRIVERS,
    clock: Clock | None = None,
) -> Iterator[tuple[str, ImageU8]]:
    """Named gray frames to offer, every ``every``-th one (default: 10 live, 1 recorded).

    ``source`` is what ``[camera] source`` takes: a camera ("/dev/video0", an index,
    "picamera2", a GStreamer pipeline) is opened through the daemon's own sources, so the
    calibration sees the frames (size, format, exposure) the daemon will; a camera that fails is
    :class:`~landing_target.camera.live.CameraLost`, a corrupt frame is skipped. A video file or
    image folder is read as fast as it decodes (files are named by their file names).
    """
    spec = parse_source(source, Path.cwd(), drivers)
    if spec.kind == "recorded":
        src = open_recorded_source(Path(spec.target))
        step = every or 1
        names = getattr(src, "files", None)
        for frame in src:
            if frame.seq % step == 0:
                name = names[frame.seq].name if names is not None else f"frame{frame.seq}"
                yield name, frame.image
        return
    clk = clock or SystemClock()
    live = open_live_source(options or SourceOptions(), spec, clk, time.sleep, drivers)
    step = every or 10
    t_end = clk.monotonic_ns() + int(duration_s * 1e9)
    try:
        i = 0
        while clk.monotonic_ns() < t_end:
            try:
                frame = live.read()
            except CorruptFrame as exc:
                log.info("skipped a corrupt frame: %s", exc)
                continue
            except SourceEnded:
                return
            if i % step == 0:
                yield f"frame{frame.seq}", frame.image
            i += 1
    finally:
        live.close()

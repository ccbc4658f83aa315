"""The marker study: how marker number, marker size and layout drive accuracy, precision and time.

This reproduces the evaluation of a published analysis of ArUco patterns for UAV landing, on
rendered frames with exact ground truth and through this project's own pipeline:

* **accuracy**: mean relative error of the estimated distance, ``|d_est - d_true| / d_true``;
* **precision**: standard deviation of the estimated distance over repeated frames of one pose
  that differ only in sensor noise (relative to the distance), averaged over poses;
* **time**: detection + pose time per frame (the pipeline's own stage times); the fastest frame
  of a case is reported, because on a shared machine the median mostly measures the neighbours.

Three experiments: (a) the number of markers, 1 to 9, of one size in a compact grid; (b) the
side of a single marker in pixels at a fixed distance; (c) layout: the same markers (number and
sizes) arranged as a grid ("combined") or concentrically around the landing point ("nested").

Board pose: the board faces the camera at ``distance_m`` with a small random tilt and offset
per pose (the camera is never exactly square to a pad). The frame geometry is rendered once per
pose; repeats add fresh noise (:meth:`BoardRenderer.shade`).

The study measures the estimate, not the acceptance gate: its pipeline accepts poses up to
``STUDY_MAX_REPROJ_PX`` of reprojection error, and each case counts the frames the default
2 px gate would have rejected (``over_default_gate``). That count is a finding in itself: a
lone marker seen at 1000 px and more often exceeds 2 px with IPPE's unrefined solution, even
though its corners are within a pixel.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from landing_target.config.model import CameraConfig, Config, DetectorConfig, PoseConfig
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import CameraModel
from landing_target.pipeline import Pipeline
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import FloatArray, Frame

# Camera looking down at the board: board x -> image right, board y -> image up, board z -> camera.
STUDY_MAX_REPROJ_PX = 10.0
R_CAM_BOARD_FACING = np.diag([1.0, -1.0, -1.0])
# Grid cells in the order markers are added: centre first, then the cross, then the corners, so
# the board grows compactly around the landing point.
GRID_ORDER = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))


@dataclass(frozen=True)
class StudySettings:
    """The camera and the frames each case is measured on."""

    width_px: int = 2028  # a Raspberry Pi HQ camera's 2x2-binned mode: room for 1400 px markers
    height_px: int = 1520
    focal_px: float = 1800.0
    distance_m: float = 3.0
    poses: int = 3
    repeats: int = 5
    tilt_deg: float = 6.0
    supersample: int = 2
    noise_sigma: float = 2.0
    blur_sigma_px: float = 0.7
    dictionary: str = "DICT_4X4_50"
    seed: int = 0

    def camera(self) -> CameraModel:
        k = np.array(
            [
                [self.focal_px, 0.0, (self.width_px - 1) / 2],
                [0.0, self.focal_px, (self.height_px - 1) / 2],
                [0.0, 0.0, 1.0],
            ]
        )
        return CameraModel(k, np.zeros(5), self.width_px, self.height_px)

    def size_m(self, side_px: float) -> float:
        """Marker side (m) that appears ``side_px`` wide at ``distance_m``, facing the camera."""
        return side_px * self.distance_m / self.focal_px


@dataclass(frozen=True)
class StudyCase:
    experiment: str  # "number", "size" or "layout"
    series: str  # the curve this point belongs to ("grid", "nested", "single", ...)
    x: float  # the varied quantity: number of markers or side in px
    board: BoardSpec


@dataclass(frozen=True)
class CaseResult:
    experiment: str
    series: str
    x: float
    n_markers: int
    frames: int
    with_pose: int
    accuracy_rel: float  # mean |d_est - d_true| / d_true
    precision_rel: float  # mean over poses of std(d_est) / d_true
    precision_mm: float
    time_ms: float  # fastest detect + pose time of the case's frames (the cost without contention)
    time_median_ms: float  # median of the same
    markers_used: float  # mean number of markers in the pose
    side_px: float  # mean shortest side of the detected markers
    over_default_gate: int = 0  # poses the default 2 px reprojection gate would reject


@dataclass(frozen=True)
class StudyResult:
    settings: StudySettings
    cases: tuple[CaseResult, ...] = field(default_factory=tuple)

    def experiment(self, name: str, series: str | None = None) -> list[CaseResult]:
        return [c for c in self.cases if c.experiment == name and (series is None or c.series == series)]

    def to_dict(self) -> dict[str, object]:
        return {"settings": asdict(self.settings), "cases": [asdict(c) for c in self.cases]}


def _board(markers: Sequence[MarkerSpec], dictionary: str) -> BoardSpec:
    return BoardSpec(dictionary, None, tuple(markers), "markers")


def grid_board(n: int, size_m: float, dictionary: str, gap_frac: float = 0.25) -> BoardSpec:
    """``n`` (1..9) equal markers on a 3x3 grid, filled centre first."""
    pitch = size_m * (1 + gap_frac)
    return _board(
        [MarkerSpec(i, (c * pitch, r * pitch), size_m) for i, (c, r) in enumerate(GRID_ORDER[:n])], dictionary
    )


def layout_markers(sizes: Sequence[float]) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Centres for 1, 5 or 9 markers of ``sizes`` (1 + 4 + 4, smallest first), as grid and nested.

    Grid ("combined"): the 3x3 cells of a grid whose pitch fits the largest marker, the smallest
    in the centre cell, the next four on the cross, the last four in the corners. Nested: the
    smallest at the landing point, the next four on the axes around it, the last four on the
    diagonals clear of those (the arrangement of the shipped nested pad).
    """
    n = len(sizes)
    if n not in (1, 5, 9):
        raise ValueError(f"layouts are defined for 1, 5 or 9 markers, not {n}")
    pitch = max(sizes) * 1.2
    grid = [(c * pitch, r * pitch) for c, r in GRID_ORDER[:n]]
    nested: list[tuple[float, float]] = [(0.0, 0.0)]
    if n > 1:
        s1 = max(sizes[1:5])
        # Clear of the centre marker, and of each other at the corners they would otherwise share.
        d1 = max(sizes[0] / 2 + 0.25 * s1 + s1 / 2, s1 + 0.25 * s1)
        nested += [(0.0, d1), (d1, 0.0), (0.0, -d1), (-d1, 0.0)]
    if n > 5:
        s2 = max(sizes[5:9])
        d2 = max(sizes[1:5]) / 2 + 0.25 * s2 + s2 / 2
        nested += [(-d2, d2), (d2, d2), (d2, -d2), (-d2, -d2)]
    return grid, nested


def study_cases(
    settings: StudySettings,
    numbers: Sequence[int] = tuple(range(1, 10)),
    sizes_px: Sequence[float] = (300, 500, 700, 900, 1100, 1400),
    number_side_px: float = 250.0,
    layout_small_px: float = 90.0,
) -> list[StudyCase]:
    d = settings.dictionary
    cases = [StudyCase("number", "grid", n, grid_board(n, settings.size_m(number_side_px), d)) for n in numbers]
    cases += [StudyCase("size", "single", px, grid_board(1, settings.size_m(px), d)) for px in sizes_px]
    s = settings.size_m(layout_small_px)
    for n, sizes in ((5, [s] + [2 * s] * 4), (9, [s] + [2 * s] * 4 + [4 * s] * 4)):
        grid, nested = layout_markers(sizes)
        for series, centres in (("grid", grid), ("nested", nested)):
            markers = [MarkerSpec(i, c, z) for i, (c, z) in enumerate(zip(centres, sizes, strict=True))]
            cases.append(StudyCase("layout", series, n, _board(markers, d)))
    return cases


def _poses(settings: StudySettings, rng: np.random.Generator) -> list[tuple[FloatArray, FloatArray]]:
    out = []
    for _ in range(settings.poses):
        axis = rng.normal(size=3)
        axis[2] = 0.0
        axis /= np.linalg.norm(axis)
        tilt, _ = cv2.Rodrigues(axis * math.radians(settings.tilt_deg) * rng.uniform(0.5, 1.0))
        # A small turn about the optical axis: a 1400 px marker turned further leaves the image.
        spin, _ = cv2.Rodrigues(np.array([0.0, 0.0, math.radians(rng.uniform(-1.0, 1.0))]))
        r = tilt @ R_CAM_BOARD_FACING @ spin
        offset = rng.uniform(-0.005, 0.005, 2) * settings.distance_m
        t = np.array([offset[0], offset[1], settings.distance_m])
        rvec, _ = cv2.Rodrigues(r)
        out.append((np.asarray(rvec, dtype=np.float64).reshape(3), t))
    return out


def study_config(board: BoardSpec, camera: CameraModel, detector: DetectorConfig | None = None) -> Config:
    """A pipeline config for a study board (no file on disk: the camera is the study's)."""
    return Config(
        file=Path("study.toml"),
        camera=CameraConfig(Path("study-camera"), camera),
        board=board,
        detector=detector or DetectorConfig(),
        pose=PoseConfig(max_reproj_rms_px=STUDY_MAX_REPROJ_PX),
    )


def run_case(case: StudyCase, settings: StudySettings, detector: DetectorConfig | None = None) -> CaseResult:
    camera = settings.camera()
    renderer = BoardRenderer(camera, case.board, supersample=settings.supersample)
    pipeline = Pipeline(study_config(case.board, camera, detector))
    # The same poses and noise for every case: differences come from the board alone.
    rng = np.random.default_rng(settings.seed)
    look = Appearance(noise_sigma=settings.noise_sigma, blur_sigma_px=settings.blur_sigma_px, gradient=0.1)
    rel_errors: list[float] = []
    stds_rel: list[float] = []
    stds_mm: list[float] = []
    times: list[float] = []
    used: list[int] = []
    sides: list[float] = []
    frames = 0
    gate = PoseConfig().max_reproj_rms_px
    over_gate = 0
    for rvec, tvec in _poses(settings, rng):
        refl = renderer.render_linear(rvec, tvec)
        d_true = float(np.linalg.norm(tvec))
        estimates = []
        for _ in range(settings.repeats):
            image = renderer.shade(refl, rvec, tvec, look, rng)
            pipeline.reset()  # every frame on its own: no help from the previous pose
            result = pipeline.process(Frame(image, 0, frames))
            frames += 1
            times.append((result.times.detect_ns + result.times.pose_ns) / 1e6)
            if result.target is None or result.pose is None:
                continue
            estimates.append(result.target.distance_m)
            over_gate += int(result.pose.reproj_rms_px > gate)
            rel_errors.append(abs(result.target.distance_m - d_true) / d_true)
            used.append(len(result.pose.marker_ids))
            sides += [d.side_px for d in result.detections if d.marker_id in case.board.ids]
        if len(estimates) >= 2:
            stds_rel.append(float(np.std(estimates, ddof=1)) / d_true)
            stds_mm.append(float(np.std(estimates, ddof=1)) * 1000)
    nan = math.nan
    return CaseResult(
        case.experiment,
        case.series,
        case.x,
        len(case.board.markers),
        frames,
        len(rel_errors),
        float(np.mean(rel_errors)) if rel_errors else nan,
        float(np.mean(stds_rel)) if stds_rel else nan,
        float(np.mean(stds_mm)) if stds_mm else nan,
        float(np.min(times)),
        float(np.median(times)),
        float(np.mean(used)) if used else 0.0,
        float(np.mean(sides)) if sides else 0.0,
        over_gate,
    )


def run_study(
    settings: StudySettings,
    cases: Sequence[StudyCase] | None = None,
    progress: Callable[[CaseResult], None] | None = None,
) -> StudyResult:
    results = []
    for case in cases if cases is not None else study_cases(settings):
        r = run_case(case, settings)
        results.append(r)
        if progress is not None:
            progress(r)
    return StudyResult(settings, tuple(results))


def format_table(results: Sequence[CaseResult], x_name: str) -> str:
    head = (
        f"{x_name:>10} {'series':>7} {'markers':>7} {'pose':>6} {'accuracy %':>10} {'precision %':>11} "
        f"{'prec. mm':>8} {'time ms':>8} {'side px':>8} {'>2px':>5}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(
            f"{r.x:>10g} {r.series:>7} {r.n_markers:>7d} {r.with_pose:>3d}/{r.frames:<2d} "
            f"{100 * r.accuracy_rel:>10.4f} {100 * r.precision_rel:>11.4f} {r.precision_mm:>8.3f} "
            f"{r.time_ms:>8.2f} {r.side_px:>8.0f} {r.over_default_gate:>5d}"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class Trend:
    claim: str
    agrees: bool
    evidence: str


def _pct(v: float) -> str:
    return f"{100 * v:.4f}%"


def compare_with_published(result: StudyResult) -> list[Trend]:
    """Check each published trend against the measurements, with the numbers that decide it."""
    out: list[Trend] = []
    size = sorted(result.experiment("size"), key=lambda r: r.x)
    number = sorted(result.experiment("number"), key=lambda r: r.x)
    if len(size) >= 2:
        a, b = size[0], size[-1]
        out.append(
            Trend(
                "accuracy improves with marker size",
                b.accuracy_rel < a.accuracy_rel,
                f"{a.x:g} px {_pct(a.accuracy_rel)} -> {b.x:g} px {_pct(b.accuracy_rel)}",
            )
        )
        out.append(
            Trend(
                "precision improves with marker size",
                b.precision_rel < a.precision_rel,
                f"{a.x:g} px {_pct(a.precision_rel)} -> {b.x:g} px {_pct(b.precision_rel)}",
            )
        )
    if len(number) >= 5:
        one = number[0]
        mid = [r for r in number if 3 <= r.x <= 5]
        tail = [r for r in number if r.x > 5]
        for attr, label in (("accuracy_rel", "accuracy"), ("precision_rel", "precision")):
            v1 = getattr(one, attr)
            v_mid = min(getattr(r, attr) for r in mid)
            v_last = getattr(number[-1], attr)
            # How much of the whole 1 -> max gain is already there at 3-5 markers.
            share = (v1 - v_mid) / (v1 - v_last) if v1 != v_last else math.nan
            out.append(
                Trend(
                    f"{label} improves with the number of markers up to about 3-5",
                    v_mid < v1,
                    f"1: {_pct(v1)}, 3-5: "
                    + ", ".join(f"{r.x:g}: {_pct(getattr(r, attr))}" for r in mid)
                    + (f"; beyond: {', '.join(f'{r.x:g}: {_pct(getattr(r, attr))}' for r in tail)}" if tail else "")
                    + (f"; {100 * share:.0f}% of the 1->{number[-1].x:g} gain is reached by 3-5" if tail else ""),
                )
            )
        last = number[-1]
        out.append(
            Trend(
                "processing time grows with the number of markers",
                last.time_ms > one.time_ms,
                f"1: {one.time_ms:.2f} ms -> {last.x:g}: {last.time_ms:.2f} ms",
            )
        )
    for n in sorted({r.x for r in result.experiment("layout")}):
        g = [r for r in result.experiment("layout", "grid") if r.x == n]
        s = [r for r in result.experiment("layout", "nested") if r.x == n]
        if g and s:
            ga, sa = g[0], s[0]
            # "Little difference": within a factor 2 in accuracy and precision.
            ratio_a = max(ga.accuracy_rel, sa.accuracy_rel) / max(min(ga.accuracy_rel, sa.accuracy_rel), 1e-12)
            ratio_p = max(ga.precision_rel, sa.precision_rel) / max(min(ga.precision_rel, sa.precision_rel), 1e-12)
            out.append(
                Trend(
                    f"layout matters little at equal number and size ({n:g} markers)",
                    ratio_a < 2.0 and ratio_p < 2.0,
                    f"grid {_pct(ga.accuracy_rel)} / {_pct(ga.precision_rel)}, nested "
                    f"{_pct(sa.accuracy_rel)} / {_pct(sa.precision_rel)} (accuracy / precision; "
                    f"ratios {ratio_a:.2f}, {ratio_p:.2f})",
                )
            )
    return out


def fit_power_law(xs: Sequence[float], ys: Sequence[float]) -> tuple[float, float]:
    """(a, b) of ``y = a * x ** b`` by least squares in log-log (finite, positive points only)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys, strict=True) if x > 0 and y > 0 and math.isfinite(y)]
    if len(pts) < 2:
        raise ValueError("need two or more positive points to fit")
    lx = np.array([p[0] for p in pts])
    ly = np.array([p[1] for p in pts])
    b, la = np.polyfit(lx, ly, 1)
    return float(math.exp(la)), float(b)


def _columns(rows: Sequence[CaseResult], attr: str, scale: float) -> dict[str, list[float]]:
    """series -> values of ``attr`` (times ``scale``) at every x of ``rows`` (NaN where absent)."""
    xs = sorted({r.x for r in rows})
    out: dict[str, list[float]] = {}
    for s in sorted({r.series for r in rows}):
        by_x = {r.x: float(getattr(r, attr)) * scale for r in rows if r.series == s}
        out[s] = [by_x.get(x, math.nan) for x in xs]
    return out


def write_plots(result: StudyResult, out_dir: Path) -> list[Path]:
    """One PNG per experiment: accuracy, precision and time against the varied quantity."""
    from landing_target.pads.plots import Panel, write_plot

    paths = []
    for name, xlabel in (
        ("number", "number of markers"),
        ("size", "marker side (px)"),
        ("layout", "markers"),
    ):
        rows = result.experiment(name)
        if not rows:
            continue
        xs = sorted({r.x for r in rows})

        def col(attr: str, scale: float, rows: list[CaseResult] = rows) -> dict[str, list[float]]:
            return _columns(rows, attr, scale)

        panels = [
            Panel("accuracy: mean relative distance error (%)", col("accuracy_rel", 100.0)),
            Panel("precision: std of distance over noise (%)", col("precision_rel", 100.0)),
            Panel("time per frame (ms)", col("time_ms", 1.0)),
        ]
        path = out_dir / f"study_{name}.png"
        write_plot(path, f"marker study: {name}", xlabel, xs, panels)
        paths.append(path)
    return paths

"""The nested pad designer: one pad that stays visible and decodable over an altitude range.

The pad is a chain of embedded markers sharing the landing point as centre: the largest for the
top of the range, a smaller one printed inside its central white cells, a smaller one inside
that, and so on. Embedding (rather than placing markers side by side) is what keeps a 0.3-30 m
range on a pad of about a metre: each marker can only be as large as the view at the bottom of
its band allows (the vehicle drifts and tilts, and the marker must stay wholly in view), and
only as small as the pixels its dictionary needs at the top of its band. Chaining bands whose
size ratio is the dictionary's cell count over the embedded size (in cells) covers the range.

Only markers whose central cells are white can hold another (for DICT_4X4_50: ids 16 and 45),
which bounds the chain's length. OpenCV 5's detector groups candidates nested inside each other
and reports one marker of a nested pair per frame, so each band relies on one marker alone;
every design is therefore checked numerically (every altitude, offset direction, tilt and yaw
of the envelope) and then by rendering a descent through the pipeline.

Altitudes are of the camera above the pad, metres. Offsets follow the synthetic descents: at
most ``offset_frac`` of the half-footprint and ``max_offset_m``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from landing_target.config.model import Config, MountConfig
from landing_target.errors import LandingTargetError
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import CameraModel, project_points
from landing_target.model.dictionaries import dictionary_size, load_dictionary, marker_bits
from landing_target.synth.descent import R_ENU_NED, VehiclePose, r_ned_body
from landing_target.types import FloatArray
from landing_target.vision.geometry import r_body_cam

# Relative accuracy and precision of the distance against the side of the marker in use (px),
# a * side_px ** b fitted to the size experiment of a full `landing-target study` run (single
# markers of 300-1400 px at 3 m; study.json from that command gives the same fit via --study).
# Below 300 px this extrapolates, which is why the designer also renders spot checks.
DEFAULT_ACCURACY_MODEL = (0.0352, -0.719)
DEFAULT_PRECISION_MODEL = (0.1445, -1.401)


EDGE_PX = 4.0


class DesignError(LandingTargetError):
    """No pad meets the request; the message says which limit binds and what would."""


@dataclass(frozen=True)
class DesignSpec:
    altitude_min_m: float
    altitude_max_m: float
    max_size_m: float
    dictionary: str = "DICT_4X4_50"
    max_tilt_deg: float = 8.0
    offset_frac: float = 0.35
    max_offset_m: float = 0.8
    px_per_cell: float = 3.0  # pixels per bit cell the detector needs (at the range's top)
    embed_cells: float = 1.1  # embedded marker's side, in cells of the marker holding it
    min_marker_side_px: float = 12.0  # the detector's own floor
    mount: MountConfig = field(default_factory=MountConfig)
    # The envelope's worst cases (full offset with full roll and pitch toward it) are rare in
    # flight; a design must serve this fraction of them at every altitude (and all of them on
    # average in most of the range). The rendered descent is the judge of the result.
    min_coverage: float = 0.9


@dataclass(frozen=True)
class Band:
    marker_id: int
    size_m: float
    altitude_lo_m: float  # lowest altitude it is wholly in view in the whole envelope
    altitude_hi_m: float  # highest altitude it keeps min_side_px in the whole envelope


@dataclass(frozen=True)
class PadDesign:
    spec: DesignSpec
    markers: tuple[MarkerSpec, ...]  # largest first, all centred on the landing point
    bands: tuple[Band, ...]
    min_side_px: float
    ratio: float
    sheet_m: float  # printed size, the largest marker plus its quiet zone
    coverage: float  # fraction of sampled envelope poses with a usable marker (whole range)
    worst_coverage: float  # the same at the worst altitude
    worst_altitude_m: float

    def board(self) -> BoardSpec:
        return BoardSpec(self.spec.dictionary, None, self.markers, "markers")


def white_centre_ids(dictionary: object) -> list[int]:
    """Ids whose central 2x2 (even sizes) or 3x3 (odd) bit cells are all white."""
    n = int(dictionary.markerSize)  # type: ignore[attr-defined]
    out = []
    for i in range(dictionary_size(dictionary)):  # type: ignore[arg-type]
        b = marker_bits(dictionary, i)  # type: ignore[arg-type]
        c = n // 2
        block = b[c - 1 : c + 1, c - 1 : c + 1] if n % 2 == 0 else b[c - 1 : c + 2, c - 1 : c + 2]
        if block.all():
            out.append(i)
    return out


def offset_m(spec: DesignSpec, camera: CameraModel, altitude_m: float) -> float:
    fov_half = math.atan2(min(camera.width_px, camera.height_px) / 2.0, max(camera.fx, camera.fy))
    return min(spec.max_offset_m, spec.offset_frac * altitude_m * math.tan(fov_half))


def _envelope_rotations(spec: DesignSpec) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The envelope's attitudes and offset directions: (R_cam_world P x 3 x 3, R_world_body
    P x 3 x 3, unit offset directions P x 2). Worst cases: the full offset in 8 directions, roll
    and pitch both at +-tilt (or level), yaw 0 and 45 degrees."""
    t = math.radians(spec.max_tilt_deg)
    r_bc = r_body_cam(spec.mount)
    r_cw, r_wb, dirs = [], [], []
    for a in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        for roll, pitch in ((0.0, 0.0), (-t, -t), (-t, t), (t, -t), (t, t)):
            for yaw in (0.0, math.radians(45)):
                wb = R_ENU_NED @ r_ned_body(roll, pitch, yaw)
                r_wb.append(wb)
                r_cw.append((wb @ r_bc).T)
                dirs.append((math.cos(a), math.sin(a)))
    return np.array(r_cw), np.array(r_wb), np.array(dirs)


def envelope_poses(spec: DesignSpec, camera: CameraModel, altitude_m: float) -> tuple[FloatArray, FloatArray]:
    """Board -> camera rotations (P x 3 x 3) and translations (P x 3) over the envelope."""
    r_cw, r_wb, dirs = _envelope_rotations(spec)
    off = offset_m(spec, camera, altitude_m)
    pos = np.column_stack([off * dirs, np.full(len(dirs), altitude_m)])
    p_cam = pos + r_wb @ np.asarray(spec.mount.offset_frd_m)
    t = -np.einsum("pij,pj->pi", r_cw, p_cam)
    return r_cw, t


def _usable(
    camera: CameraModel, m: MarkerSpec, r_cw: FloatArray, t: FloatArray, min_px: float
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(wholly in view, big enough) for one marker in each of P poses.

    In view: the black square, densified along its edges (distortion bows them), at least
    ``EDGE_PX`` from the image border (OpenCV's minDistanceToBorder is 3 px). Big enough: the
    shortest side at least ``min_px``; a marker partly behind the camera counts as big.
    """
    c4 = m.corners_board_m()
    dense = np.concatenate([np.linspace(c4[i], c4[(i + 1) % 4], 5, endpoint=False) for i in range(4)])
    pts = np.einsum("pij,nj->pni", r_cw, dense) + t[:, None, :]
    behind = (pts[..., 2] <= 1e-6).any(axis=1)
    pts[..., 2] = np.maximum(pts[..., 2], 1e-6)
    px = project_points(camera, pts.reshape(-1, 3)).reshape(len(t), -1, 2)
    e = EDGE_PX
    inside = (
        (px[..., 0] >= e).all(axis=1)
        & (px[..., 1] >= e).all(axis=1)
        & (px[..., 0] <= camera.width_px - 1 - e).all(axis=1)
        & (px[..., 1] <= camera.height_px - 1 - e).all(axis=1)
        & ~behind
    )
    c = px[:, ::5]
    side = np.linalg.norm(c - np.roll(c, -1, axis=1), axis=2).min(axis=1)
    return inside, behind | (side >= min_px)


def usable_fraction(
    spec: DesignSpec, camera: CameraModel, markers: Sequence[MarkerSpec], altitude_m: float, min_px: float
) -> float:
    """Fraction of the envelope's poses at this altitude in which some marker is usable."""
    r_cw, t = envelope_poses(spec, camera, altitude_m)
    ok = np.zeros(len(t), dtype=bool)
    for m in markers:
        inside, big = _usable(camera, m, r_cw, t, min_px)
        ok |= inside & big
    return float(ok.mean())


def _band(spec: DesignSpec, camera: CameraModel, m: MarkerSpec, min_px: float) -> tuple[float, float]:
    """Altitudes over which one marker is usable in every envelope pose (bisection)."""

    def all_inside(a: float) -> bool:
        return bool(_usable(camera, m, *envelope_poses(spec, camera, a), min_px)[0].all())

    def all_big(a: float) -> bool:
        return bool(_usable(camera, m, *envelope_poses(spec, camera, a), min_px)[1].all())

    lo, hi = 0.01, 1000.0
    if not all_inside(hi):
        return math.inf, 0.0
    for _ in range(24):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if all_inside(mid) else (mid, hi)
    a_lo = hi
    lo, hi = 0.01, 1000.0
    if not all_big(lo):
        return a_lo, 0.0
    for _ in range(24):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if all_big(mid) else (lo, mid)
    return a_lo, lo


def design_pad(spec: DesignSpec, camera: CameraModel) -> PadDesign:
    """The smallest embedded chain covering the altitude range, or a DesignError saying why not."""
    if not 0 < spec.altitude_min_m < spec.altitude_max_m:
        raise DesignError(f"altitude range {spec.altitude_min_m:g}:{spec.altitude_max_m:g} m is not increasing")
    dictionary = load_dictionary(spec.dictionary, None)
    cells = int(dictionary.markerSize) + 2
    min_px = max(spec.min_marker_side_px, spec.px_per_cell * cells)
    ratio = cells / spec.embed_cells
    chain = white_centre_ids(dictionary)
    leaf = next(i for i in range(dictionary_size(dictionary)) if i not in chain)
    # The top marker: the smallest that keeps min_px at the top of the range.
    unit = MarkerSpec(0, (0.0, 0.0), 1.0)
    _, unit_hi = _band(spec, camera, unit, min_px)
    if unit_hi <= 0:
        raise DesignError("no marker size is usable in this envelope (the offset and tilt leave no view)")
    # Altitude limits scale with the marker's size (same envelope shape at every altitude up to
    # max_offset_m), so the size needed for the top is altitude_max / (altitude_hi of a 1 m marker).
    top = spec.altitude_max_m / unit_hi * 1.05
    failures = []
    for n_levels in range(1, len(chain) + 2):
        sizes = [top / ratio**k for k in range(n_levels)]
        ids = [*chain[: n_levels - 1], leaf]
        if n_levels - 1 > len(chain):
            break
        markers = tuple(MarkerSpec(i, (0.0, 0.0), s) for i, s in zip(ids, sizes, strict=True))
        bands = tuple(Band(m.marker_id, m.size_m, *_band(spec, camera, m, min_px)) for m in markers)
        lowest = min(b.altitude_lo_m for b in bands)
        if lowest > spec.altitude_min_m:
            failures.append(f"{n_levels} markers reach down to {lowest:.2f} m only")
            continue
        sheet = top * (cells + 2) / cells
        if sheet > spec.max_size_m:
            raise DesignError(
                f"the top marker must be {top:.2f} m for {spec.altitude_max_m:g} m (printed {sheet:.2f} m "
                f"with its quiet zone), more than --max-size {spec.max_size_m:g} m; a {spec.max_size_m:g} m "
                f"pad reaches about {spec.altitude_max_m * spec.max_size_m / sheet:.1f} m"
            )
        alts = np.geomspace(spec.altitude_min_m, spec.altitude_max_m, 32)
        fractions = [usable_fraction(spec, camera, markers, float(a), min_px) for a in alts]
        coverage = float(np.mean(fractions))
        worst = float(alts[int(np.argmin(fractions))])
        if min(fractions) < spec.min_coverage:
            failures.append(
                f"{n_levels} markers serve only {100 * min(fractions):.0f}% of the envelope near {worst:.2f} m"
            )
            continue
        return PadDesign(spec, markers, bands, min_px, ratio, sheet, coverage, min(fractions), worst)
    raise DesignError(
        f"no chain of {spec.dictionary} markers covers {spec.altitude_min_m:g}-{spec.altitude_max_m:g} m in "
        f"this envelope ({'; '.join(failures)}); narrow the range, reduce --tilt/--offset-frac, or use a "
        "camera with more pixels"
    )


def expected_accuracy(
    design: PadDesign,
    camera: CameraModel,
    altitude_m: float,
    accuracy_model: tuple[float, float] = DEFAULT_ACCURACY_MODEL,
    precision_model: tuple[float, float] = DEFAULT_PRECISION_MODEL,
) -> tuple[int, float, float, float]:
    """(marker id, side px, relative accuracy, relative precision) straight above the pad.

    The marker in use is the largest one wholly in view with enough pixels (OpenCV reports one
    of a nested pair); the model is the study's fit for a single marker of that side.
    """
    r = np.diag([1.0, -1.0, -1.0])[None]
    tvec = np.array([[0.0, 0.0, altitude_m]])
    for m in design.markers:
        inside, big = _usable(camera, m, r, tvec, design.min_side_px)
        if inside[0] and big[0]:
            side = camera.fx * m.size_m / altitude_m
            a, b = accuracy_model
            c, d = precision_model
            return m.marker_id, side, a * side**b, c * side**d
    return -1, 0.0, math.nan, math.nan


def models_from_study(path: Path) -> tuple[tuple[float, float], tuple[float, float]]:
    """The accuracy and precision power laws fitted to a study.json's size experiment."""
    import json

    from landing_target.pads.study import fit_power_law

    data = json.loads(path.read_text(encoding="utf-8"))
    rows = [c for c in data["cases"] if c["experiment"] == "size"]
    xs = [float(c["side_px"]) or float(c["x"]) for c in rows]
    return (
        fit_power_law(xs, [float(c["accuracy_rel"]) for c in rows]),
        fit_power_law(xs, [float(c["precision_rel"]) for c in rows]),
    )


def config_toml(design: PadDesign, calibration: Path, out: Path) -> str:
    """A config file (load_config accepts it) for the designed pad and this camera."""
    try:
        calib = calibration.resolve().relative_to(out.resolve().parent).as_posix()
    except ValueError:
        calib = calibration.resolve().as_posix()
    s = design.spec
    lines = [
        f"# Nested pad designed for {s.altitude_min_m:g}-{s.altitude_max_m:g} m (landing-target design):",
        f"# {len(design.markers)} embedded markers, printed {design.sheet_m:.3f} m across; envelope: offset up to",
        f"# {s.offset_frac:g} of the half-footprint (max {s.max_offset_m:g} m), tilt {s.max_tilt_deg:g} deg,",
        f"# at least {design.min_side_px:g} px per marker side.",
        "[camera]",
        f'calibration = "{calib}"',
        "",
        "[camera.mount]",
        f"yaw_deg = {s.mount.yaw_deg:g}",
        f"offset_frd_m = [{', '.join(f'{v:g}' for v in s.mount.offset_frd_m)}]",
        "",
        "[board]",
        f'dictionary = "{s.dictionary}"',
    ]
    for m in design.markers:
        lines += [
            "",
            "[[board.markers]]",
            f"id = {m.marker_id}",
            "center_m = [0.0, 0.0]",
            f"size_m = {m.size_m:.5f}",
        ]
    lines += ["", "[detector]", 'backend = "opencv"', "", "[pose]", "max_reproj_rms_px = 2.0", ""]
    return "\n".join(lines)


@dataclass(frozen=True)
class DescentCheck:
    frames: int
    with_pose: int
    worst_gap_alt_m: tuple[float, ...]  # altitudes of frames without a pose
    rel_errors: tuple[tuple[float, float], ...]  # (altitude, relative distance error)

    @property
    def pose_fraction(self) -> float:
        return self.with_pose / self.frames if self.frames else 0.0


def check_descent(
    config: Config, spec: DesignSpec, frames: int = 150, seed: int = 0, supersample: int = 2
) -> DescentCheck:
    """Render a descent from the top of the range to its bottom through the pipeline."""
    from landing_target.pipeline import Pipeline
    from landing_target.synth.descent import DescentSpec, camera_pose, descent_poses, frame_look
    from landing_target.synth.render import BoardRenderer
    from landing_target.types import Frame

    camera = config.camera.model
    ds = DescentSpec(
        start_alt_m=spec.altitude_max_m,
        end_alt_m=spec.altitude_min_m,
        frames=frames,
        max_offset_m=spec.max_offset_m,
        max_tilt_deg=spec.max_tilt_deg,
        seed=seed,
    )
    fov_half = math.atan2(min(camera.width_px, camera.height_px) / 2.0, max(camera.fx, camera.fy))
    renderer = BoardRenderer(camera, config.board, supersample=supersample)
    pipeline = Pipeline(config)
    rng = np.random.default_rng(seed + 1)
    period_ns = round(1e9 / ds.fps)
    ok = 0
    gaps = []
    errs = []
    for i, vehicle in enumerate(descent_poses(ds, fov_half)):
        rvec, tvec = camera_pose(config, vehicle)
        image = renderer.render(rvec, tvec, frame_look(ds, i, rng), rng)
        result = pipeline.process(Frame(image, i * period_ns, i))
        alt = float(vehicle.position_m[2])
        if result.target is None:
            gaps.append(alt)
            continue
        ok += 1
        d_true = float(np.linalg.norm(tvec))
        errs.append((alt, abs(result.target.distance_m - d_true) / d_true))
    return DescentCheck(frames, ok, tuple(gaps), tuple(errs))


def design_config(config: Config, design: PadDesign) -> Config:
    """``config`` with the designed board (for checking without writing a file)."""
    return replace(config, board=design.board())


@dataclass(frozen=True)
class SpotCheck:
    altitude_m: float
    frames: int
    with_pose: int
    rel_error: float  # mean relative distance error over the frames with a pose
    marker_ids: tuple[int, ...]


def spot_check(
    config: Config, spec: DesignSpec, altitudes: Sequence[float], frames: int = 3, seed: int = 0
) -> list[SpotCheck]:
    """Render a few frames at each altitude (a small random offset and tilt) and measure."""
    from landing_target.pipeline import Pipeline
    from landing_target.synth.descent import camera_pose
    from landing_target.synth.render import Appearance, BoardRenderer
    from landing_target.types import Frame

    camera = config.camera.model
    renderer = BoardRenderer(camera, config.board, supersample=2)
    pipeline = Pipeline(config)
    rng = np.random.default_rng(seed)
    out = []
    for alt in altitudes:
        errs: list[float] = []
        ids: set[int] = set()
        for i in range(frames):
            off = 0.3 * offset_m(spec, camera, alt) * rng.uniform(-1, 1, 2)
            tilt = math.radians(spec.max_tilt_deg) * 0.5
            vehicle = VehiclePose(
                np.array([off[0], off[1], alt]),
                rng.uniform(-tilt, tilt),
                rng.uniform(-tilt, tilt),
                rng.uniform(0, 6.3),
            )
            rvec, tvec = camera_pose(config, vehicle)
            image = renderer.render(rvec, tvec, Appearance(), rng)
            pipeline.reset()
            result = pipeline.process(Frame(image, i, i))
            if result.target is not None and result.pose is not None:
                d_true = float(np.linalg.norm(tvec))
                errs.append(abs(result.target.distance_m - d_true) / d_true)
                ids.update(result.pose.marker_ids)
        out.append(SpotCheck(alt, frames, len(errs), float(np.mean(errs)) if errs else math.nan, tuple(sorted(ids))))
    return out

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

import cv2
import numpy as np

from landing_target.camera.model import CameraModel, project_points
from landing_target.config.model import Config, MountConfig
from landing_target.errors import LandingTargetError
from landing_target.synth.descent import R_ENU_NED, VehiclePose, r_ned_body
from landing_target.types import FloatArray
from landing_target.vision.board import BoardSpec, MarkerSpec
from landing_target.vision.dictionaries import dictionary_size, load_dictionary, marker_bits
from landing_target.vision.geometry import r_body_cam

# Accuracy and precision of the distance against the side of the marker in use (px), fitted as
# a * side_px ** b to the study's size experiment (benchmarks/bench_pads.py; landing-target
# study writes the same numbers to study.json, which --study reads instead).
DEFAULT_ACCURACY_MODEL = (0.25, -0.95)
DEFAULT_PRECISION_MODEL = (0.02, -1.0)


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


def envelope_poses(
    spec: DesignSpec, camera: CameraModel, altitude_m: float
) -> list[tuple[FloatArray, FloatArray]]:
    """Board -> camera poses at one altitude over the envelope's worst cases: the full offset in
    8 directions, roll and pitch both at +-tilt (or level), yaw 0 and 45 degrees."""
    t = math.radians(spec.max_tilt_deg)
    off = offset_m(spec, camera, altitude_m)
    r_bc = r_body_cam(spec.mount)
    poses = []
    dirs = [(math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
    tilts = [(0.0, 0.0), (-t, -t), (-t, t), (t, -t), (t, t)]
    for dx, dy in dirs:
        for roll, pitch in tilts:
            if True:
                for yaw in (0.0, math.radians(45)):
                    v = VehiclePose(np.array([off * dx, off * dy, altitude_m]), roll, pitch, yaw)
                    r_wb = R_ENU_NED @ r_ned_body(v.roll_rad, v.pitch_rad, v.yaw_rad)
                    r_wc = r_wb @ r_bc
                    p_cam = v.position_m + r_wb @ np.asarray(spec.mount.offset_frd_m)
                    r_cw = r_wc.T
                    rvec, _ = cv2.Rodrigues(r_cw)
                    poses.append((np.asarray(rvec, dtype=np.float64).reshape(3), -r_cw @ p_cam))
    return poses


def _usable(
    camera: CameraModel, m: MarkerSpec, cells: int, rvec: FloatArray, tvec: FloatArray, min_px: float
) -> tuple[bool, bool]:
    """(wholly in view with a one-cell quiet zone, big enough) for one marker in one pose."""
    r, _ = cv2.Rodrigues(rvec)
    quiet = MarkerSpec(m.marker_id, m.center_m, m.size_m * (cells + 2) / cells)
    pts = np.concatenate([m.corners_board_m(), quiet.corners_board_m()]) @ r.T + tvec
    if np.any(pts[:, 2] <= 0):
        return False, True  # partly behind the camera: far too close, certainly not too small
    px = project_points(camera, pts)
    q = px[4:]
    inside = bool(
        (q[:, 0] >= 0).all()
        and (q[:, 1] >= 0).all()
        and (q[:, 0] <= camera.width_px - 1).all()
        and (q[:, 1] <= camera.height_px - 1).all()
    )
    c = px[:4]
    side = float(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).min())
    return inside, side >= min_px


def usable_fraction(
    spec: DesignSpec, camera: CameraModel, markers: Sequence[MarkerSpec], altitude_m: float, min_px: float
) -> float:
    """Fraction of the envelope's poses at this altitude in which some marker is usable."""
    cells = int(load_dictionary(spec.dictionary, None).markerSize) + 2
    poses = envelope_poses(spec, camera, altitude_m)
    ok = 0
    for rvec, tvec in poses:
        for m in markers:
            inside, big = _usable(camera, m, cells, rvec, tvec, min_px)
            if inside and big:
                ok += 1
                break
    return ok / len(poses)


def _band(
    spec: DesignSpec, camera: CameraModel, m: MarkerSpec, min_px: float, cells: int
) -> tuple[float, float]:
    """Altitudes over which one marker is usable in every envelope pose (bisection)."""

    def all_inside(a: float) -> bool:
        return all(_usable(camera, m, cells, r, t, 0.0)[0] for r, t in envelope_poses(spec, camera, a))

    def all_big(a: float) -> bool:
        return all(_usable(camera, m, cells, r, t, min_px)[1] for r, t in envelope_poses(spec, camera, a))

    lo, hi = 0.01, 1000.0
    if not all_inside(hi):
        return math.inf, 0.0
    for _ in range(18):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if all_inside(mid) else (mid, hi)
    a_lo = hi
    lo, hi = 0.01, 1000.0
    if not all_big(lo):
        return a_lo, 0.0
    for _ in range(18):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if all_big(mid) else (lo, mid)
    return a_lo, lo


def design_pad(spec: DesignSpec, camera: CameraModel) -> PadDesign:
    """The smallest embedded chain covering the altitude range, or a DesignError saying why not."""
    if not 0 < spec.altitude_min_m < spec.altitude_max_m:
        raise DesignError(
            f"altitude range {spec.altitude_min_m:g}:{spec.altitude_max_m:g} m is not increasing"
        )
    dictionary = load_dictionary(spec.dictionary, None)
    cells = int(dictionary.markerSize) + 2
    min_px = max(spec.min_marker_side_px, spec.px_per_cell * cells)
    ratio = cells / spec.embed_cells
    chain = white_centre_ids(dictionary)
    leaf = next(i for i in range(dictionary_size(dictionary)) if i not in chain)
    # The top marker: the smallest that keeps min_px at the top of the range.
    unit = MarkerSpec(0, (0.0, 0.0), 1.0)
    _, unit_hi = _band(spec, camera, unit, min_px, cells)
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
        bands = tuple(Band(m.marker_id, m.size_m, *_band(spec, camera, m, min_px, cells)) for m in markers)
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
                f"{n_levels} markers serve only {100 * min(fractions):.0f}% of the envelope "
                f"near {worst:.2f} m"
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
    cells = int(load_dictionary(design.spec.dictionary, None).markerSize) + 2
    rvec, _ = cv2.Rodrigues(np.diag([1.0, -1.0, -1.0]))
    tvec = np.array([0.0, 0.0, altitude_m])
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    for m in design.markers:
        inside, big = _usable(camera, m, cells, r, tvec, design.min_side_px)
        if inside and big:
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
        f"# {len(design.markers)} embedded markers, printed {design.sheet_m:.3f} m across; envelope: "
        "offset up to",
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
        out.append(
            SpotCheck(alt, frames, len(errs), float(np.mean(errs)) if errs else math.nan, tuple(sorted(ids)))
        )
    return out

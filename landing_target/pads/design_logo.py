"""Logo + markers pads for an altitude range (``landing-target design --logo FILE.png``).

The logo (centred on the landing point) serves the top of the range: a big simple shape is found
with far fewer pixels than a marker's cells need (``LOGO_MIN_SIDE_PX`` for its square, against
3 px per cell, 18 px, for a 4x4 marker, and about the same, but from a square ~3x larger for the
same pad). It is sized so that its square keeps that many pixels at the top of the range in
every pose of the envelope (the same envelope and bisection as the nested designer's,
:mod:`landing_target.pads.design`). Below the lowest altitude where the logo is wholly in view,
a nested chain of markers at the landing point takes over, printed on the logo with a white
quiet zone (which also fixes the yaw a symmetric logo leaves open); it may take at most a fifth
of the logo's square (:func:`landing_target.model.logo.place_markers`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from landing_target.model.board import MarkerSpec
from landing_target.model.camera import CameraModel
from landing_target.model.dictionaries import dictionary_size, load_dictionary
from landing_target.model.logo import QUIET_ZONE, LogoSpec, make_logo, place_markers
from landing_target.pads.design import (
    DesignError,
    DesignSpec,
    PadDesign,
    config_toml,
    design_pad,
    usable_band,
    usable_fraction,
)

# The smallest logo square (px) the logo detector is counted on for: it found the 1 m "H" down to
# 21 px in rendered frames and at 24 px with the Camera Module 3 effects (tests/test_logo.py,
# benchmarks/bench_logo.py); 17.7 px was not found.
LOGO_MIN_SIDE_PX = 24.0
# The markers' chain (its top marker with the nested designer's quiet zone of one cell) on the
# logo: its printed side at most this fraction of the logo's (place_markers allows a fifth of
# the square's area with a quiet zone of 0.2 of a marker's side each way).
MARKERS_ON_LOGO = 0.42
OVERLAP = 1.25  # the markers' range reaches this far above where the logo stops being in view


@dataclass(frozen=True)
class LogoPadDesign:
    logo_image: Path
    logo_size_m: float
    logo_altitude_lo_m: float  # lowest altitude the logo is wholly in view in the whole envelope
    logo_altitude_hi_m: float  # highest altitude it keeps LOGO_MIN_SIDE_PX in the whole envelope
    markers: PadDesign  # the nested chain at the landing point, printed on the logo
    corners: tuple[MarkerSpec, ...]  # markers beside the logo for the middle of the range, or none
    corner_coverage: float  # worst fraction of envelope poses with a usable marker in their band
    sheet_m: float


def _chain_on_logo(spec: DesignSpec, camera: CameraModel, logo: LogoSpec, top_m: float) -> PadDesign:
    """The highest-reaching nested chain, up to ``top_m``, whose quiet zones the logo allows."""
    top = top_m
    last: Exception | None = None
    while top > spec.altitude_min_m * 1.2:
        try:
            chain = design_pad(replace(spec, altitude_max_m=top, max_size_m=MARKERS_ON_LOGO * logo.size_m), camera)
            place_markers(logo, chain.markers)
            return chain
        except (DesignError, ValueError) as exc:
            last = exc
        top /= 1.15
    raise DesignError(f"no nested markers fit on the {logo.size_m:.2f} m logo ({last})")


def design_logo_pad(
    spec: DesignSpec, camera: CameraModel, logo_image: Path, logo_min_px: float = LOGO_MIN_SIDE_PX
) -> LogoPadDesign:
    """A logo for the top of the range, a nested chain on it for the bottom, and, when the chain
    cannot reach up to where the logo is wholly in view, four markers beside the logo between."""
    if not 0 < spec.altitude_min_m < spec.altitude_max_m:
        raise DesignError(f"altitude range {spec.altitude_min_m:g}:{spec.altitude_max_m:g} m is not increasing")
    _, unit_hi = usable_band(spec, camera, MarkerSpec(0, (0.0, 0.0), 1.0), logo_min_px)
    if unit_hi <= 0:
        raise DesignError("no logo size is usable in this envelope (the offset and tilt leave no view)")
    size = spec.altitude_max_m / unit_hi * 1.05
    if size > spec.max_size_m:
        raise DesignError(
            f"the logo must be {size:.2f} m across for {spec.altitude_max_m:g} m, more than --max-size "
            f"{spec.max_size_m:g} m; a {spec.max_size_m:g} m logo reaches about "
            f"{spec.altitude_max_m * spec.max_size_m / size:.1f} m"
        )
    lo, hi = usable_band(spec, camera, MarkerSpec(0, (0.0, 0.0), size), logo_min_px)
    logo = make_logo(logo_image, size, (0.0, 0.0), 0.0)
    need = min(spec.altitude_max_m, lo * OVERLAP)
    chain = _chain_on_logo(spec, camera, logo, need)
    chain_top = max(b.altitude_hi_m for b in chain.bands)
    corners: tuple[MarkerSpec, ...] = ()
    coverage = 1.0
    sheet = size
    if chain_top < lo:
        # Four markers beside the logo's corners, sized to be read up to where the logo is in view.
        cells = int(load_dictionary(spec.dictionary, None).markerSize) + 2
        min_px = max(spec.min_marker_side_px, spec.px_per_cell * cells)
        _, m_hi = usable_band(spec, camera, MarkerSpec(0, (0.0, 0.0), 1.0), min_px)
        side = need / m_hi * 1.05
        d = size / 2 + side * (0.5 + QUIET_ZONE)
        used = {m.marker_id for m in chain.markers}
        ids = [i for i in range(dictionary_size(load_dictionary(spec.dictionary, None))) if i not in used][:4]
        signs = ((-1, 1), (1, 1), (1, -1), (-1, -1))
        corners = tuple(MarkerSpec(i, (sx * d, sy * d), side) for i, (sx, sy) in zip(ids, signs, strict=True))
        sheet = 2 * d + side * (1 + 2 * QUIET_ZONE)
        if sheet > spec.max_size_m:
            raise DesignError(
                f"between {chain_top:.2f} m (the markers on the logo) and {lo:.2f} m (the logo wholly in view) "
                f"four {side:.2f} m markers beside the logo are needed: {sheet:.3f} m in all, more than "
                f"--max-size {spec.max_size_m:g} m"
            )
        alts = np.geomspace(chain_top * 0.9, need, 12)
        markers = (*chain.markers, *corners)
        coverage = min(usable_fraction(spec, camera, markers, float(a), min_px) for a in alts)
    return LogoPadDesign(logo_image, size, lo, hi, chain, corners, coverage, sheet)


def logo_config_toml(design: LogoPadDesign, calibration: Path, out: Path) -> str:
    """A config file (load_config accepts it) for the designed logo pad and this camera."""
    text = config_toml(design.markers, calibration, out)
    try:
        image = design.logo_image.resolve().relative_to(out.resolve().parent).as_posix()
    except ValueError:
        image = design.logo_image.resolve().as_posix()
    head = (
        f"# Logo pad: a {design.logo_size_m:.3f} m logo (usable {design.logo_altitude_lo_m:.2f}-"
        f"{design.logo_altitude_hi_m:.2f} m in every envelope pose, >= {LOGO_MIN_SIDE_PX:g} px) with the\n"
        "# nested markers below printed on it, at the landing point.\n"
    )
    logo = (
        f'\n[board.logo]\nimage = "{image}"\nsize_m = {design.logo_size_m:.4f}\n'
        "center_m = [0.0, 0.0]\nrotation_deg = 0.0\n"
    )
    corners = "".join(
        f"\n[[board.markers]]\nid = {m.marker_id}\ncenter_m = [{m.center_m[0]:.5f}, {m.center_m[1]:.5f}]\n"
        f"size_m = {m.size_m:.5f}\n"
        for m in design.corners
    )
    marker = "\n[[board.markers]]"
    i = text.index(marker)
    j = text.index("\n[detector]")
    return head + text[:i] + logo + text[i:j] + corners + text[j:]

"""``landing-target design``: a nested pad for an altitude range, written as a config file.

Proposes a chain of embedded markers centred on the landing point that keeps at least one
marker wholly in view with enough pixels for the dictionary, from ``--altitude LOW:HIGH``,
with the vehicle's expected offset and tilt, within ``--max-size``. Prints the design, the
expected accuracy at a few altitudes (the study's model) next to what rendering measures, and
writes a config that ``board``, ``replay`` and ``sim`` read as is. ``--descent N`` also renders
an N-frame descent over the whole range and reports the fraction of frames with a pose.
``--logo FILE.png`` proposes a logo pad instead: the logo sized for the top of the range and the
nested markers on it for the rest (:mod:`landing_target.pads.design_logo`).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from landing_target.camera.calibration import load_calibration
from landing_target.config import load_config
from landing_target.config.model import MountConfig
from landing_target.errors import ConfigError
from landing_target.pads.design import (
    DEFAULT_ACCURACY_MODEL,
    DEFAULT_PRECISION_MODEL,
    DesignSpec,
    check_descent,
    config_toml,
    design_pad,
    expected_accuracy,
    models_from_study,
    spot_check,
)


def _range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError as exc:
        raise ConfigError("--altitude", "", f"{text!r}: expected LOW:HIGH in metres, e.g. 0.3:30") from exc
    if not 0.05 <= lo < hi <= 500:
        raise ConfigError("--altitude", "", f"{text!r}: expected 0.05 <= LOW < HIGH <= 500 m")
    return lo, hi


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("design", help="design a nested pad for an altitude range", description=__doc__)
    p.add_argument("--camera", type=Path, required=True, help="calibration file (OpenCV YAML or ROS camera_info)")
    p.add_argument("--altitude", required=True, help="LOW:HIGH camera altitude range, metres (e.g. 0.3:30)")
    p.add_argument("--max-size", type=float, required=True, help="largest printed pad, metres")
    p.add_argument("--out", type=Path, required=True, help="config file to write (.toml)")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="marker dictionary (default DICT_4X4_50)")
    p.add_argument("--tilt", type=float, default=8.0, help="vehicle roll/pitch to allow for, degrees")
    p.add_argument("--offset-frac", type=float, default=0.35, help="horizontal offset, fraction of half-footprint")
    p.add_argument("--max-offset", type=float, default=0.8, help="horizontal offset cap, metres")
    p.add_argument("--px-per-cell", type=float, default=3.0, help="pixels per bit cell needed to decode")
    p.add_argument("--study", type=Path, help="study.json from landing-target study (accuracy model)")
    p.add_argument("--check-frames", type=int, default=3, help="rendered frames per spot altitude (0: none)")
    p.add_argument("--descent", type=int, default=0, help="also render a descent of N frames over the range")
    p.add_argument("--logo", type=Path, help="a logo PNG (black on white): a logo pad, its markers on the logo")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    lo, hi = _range(args.altitude)
    if not 0.05 <= args.max_size <= 20:
        raise ConfigError("--max-size", "", f"{args.max_size:g} m is out of range [0.05, 20]")
    if not 0 <= args.tilt <= 30:
        raise ConfigError("--tilt", "", f"{args.tilt:g} deg is out of range [0, 30]")
    if not 0 <= args.offset_frac < 0.9:
        raise ConfigError("--offset-frac", "", f"{args.offset_frac:g} is out of range [0, 0.9)")
    if args.out.suffix.lower() != ".toml":
        raise ConfigError("--out", "", f"{args.out}: expected a .toml file name")
    camera = load_calibration(args.camera)
    if camera.width_px <= 0:
        raise ConfigError(str(args.camera), "image_width", "the designer needs the image size in the calibration")
    spec = DesignSpec(
        lo,
        hi,
        args.max_size,
        args.dictionary.upper(),
        args.tilt,
        args.offset_frac,
        args.max_offset,
        args.px_per_cell,
        mount=MountConfig(),
    )
    logo_design = None
    if args.logo is not None:
        from landing_target.model.logo import LogoImageError, load_artwork
        from landing_target.pads.design_logo import LOGO_MIN_SIDE_PX, design_logo_pad

        try:
            load_artwork(args.logo)
        except LogoImageError as exc:
            raise ConfigError("--logo", "", f"{args.logo} {exc}") from exc
        except OSError as exc:
            raise ConfigError("--logo", "", f"cannot read {args.logo}: {exc.strerror}") from exc
        logo_design = design_logo_pad(spec, camera, args.logo)
        design = logo_design.markers
    else:
        design = design_pad(spec, camera)
    acc_model, prec_model = (
        models_from_study(args.study) if args.study else (DEFAULT_ACCURACY_MODEL, DEFAULT_PRECISION_MODEL)
    )
    print(
        f"nested pad for {lo:g}-{hi:g} m with {camera.width_px}x{camera.height_px} f={camera.fx:.0f} px, "
        f"offset <= {spec.offset_frac:g} of the half-footprint (max {spec.max_offset_m:g} m), "
        f"tilt {spec.max_tilt_deg:g} deg:"
    )
    print(
        f"  {spec.dictionary}, {len(design.markers)} markers embedded at the landing point, "
        f"printed {design.sheet_m:.3f} m"
    )
    if logo_design is not None:
        print(
            f"  logo {args.logo.name}: {logo_design.logo_size_m * 1000:7.1f} mm at the landing point, usable in every "
            f"envelope pose {logo_design.logo_altitude_lo_m:.2f}-{logo_design.logo_altitude_hi_m:.2f} m "
            f"(>= {LOGO_MIN_SIDE_PX:g} px); the nested markers below are printed on it"
        )
    for band in design.bands:
        print(
            f"  id {band.marker_id:3d}: {band.size_m * 1000:7.1f} mm, usable in every envelope pose "
            f"{band.altitude_lo_m:.2f}-{band.altitude_hi_m:.2f} m"
        )
    print(
        f"  envelope coverage (a usable marker, >= {design.min_side_px:g} px): "
        f"{100 * design.coverage:.1f}% of sampled poses, worst {100 * design.worst_coverage:.0f}% "
        f"near {design.worst_altitude_m:.2f} m"
    )
    if logo_design is not None:
        for m in logo_design.corners:
            print(
                f"  id {m.marker_id:3d}: {m.size_m * 1000:7.1f} mm beside the logo at ({m.center_m[0]:.3f}, "
                f"{m.center_m[1]:.3f}) m"
            )
        if logo_design.corners:
            print(
                f"  pad {logo_design.sheet_m:.3f} m across; between the markers on the logo and the logo wholly in "
                f"view, a usable marker in at least {100 * logo_design.corner_coverage:.0f}% of envelope poses"
            )
    if logo_design is not None:
        from landing_target.pads.design_logo import logo_config_toml

        text = logo_config_toml(logo_design, args.camera, args.out)
    else:
        text = config_toml(design, args.camera, args.out)
    try:
        args.out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError("--out", "", f"cannot write {args.out}: {exc.strerror}") from exc
    config = load_config(args.out)  # what the other commands will read, checked here
    spots = [float(a) for a in np.geomspace(lo, hi, 5)]
    checks = spot_check(config, spec, spots, args.check_frames) if args.check_frames > 0 else []
    print("\n  altitude  marker  side px  expected accuracy  expected precision  rendered: pose  error")
    for i, alt in enumerate(spots):
        mid, side, acc, prec = expected_accuracy(design, camera, alt, acc_model, prec_model)
        if mid < 0 and logo_design is not None and logo_design.corners:
            beside = replace(design, markers=logo_design.corners)
            mid, side, acc, prec = expected_accuracy(beside, camera, alt, acc_model, prec_model)
        rendered = "-"
        if checks:
            c = checks[i]
            err = f"{100 * c.rel_error:.2f}% ({100 * c.rel_error * alt:.1f} cm)" if math.isfinite(c.rel_error) else "-"
            rendered = f"{c.with_pose}/{c.frames}  {err}"
        if mid < 0 and logo_design is not None:
            # The study's model is for markers; the logo's own error is what rendering measures.
            side = camera.fx * logo_design.logo_size_m / alt
            print(f"  {alt:7.2f} m    logo  {side:7.0f}  {'-':>19}  {'-':>18}  {rendered}")
            continue
        print(
            f"  {alt:7.2f} m  {mid:6d}  {side:7.0f}  {100 * acc:8.2f}% ({100 * acc * alt:5.1f} cm)  "
            f"{100 * prec:8.3f}% ({100 * prec * alt:5.2f} cm)  {rendered}"
        )
    if args.descent > 0:
        chk = check_descent(config, spec, frames=args.descent)
        print(
            f"\n  rendered descent {hi:g} -> {lo:g} m, {chk.frames} frames: pose in {chk.with_pose} "
            f"({100 * chk.pose_fraction:.1f}%)"
            + (f"; none at {', '.join(f'{a:.2f}' for a in chk.worst_gap_alt_m[:8])} m" if chk.worst_gap_alt_m else "")
        )
    print(f"\nwrote {args.out}")
    return 0

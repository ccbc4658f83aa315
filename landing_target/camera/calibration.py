"""Read and write camera calibration files.

Accepted on input:

* OpenCV FileStorage YAML or JSON as OpenCV's calibration samples write it: ``camera_matrix``
  and ``distortion_coefficients`` as ``!!opencv-matrix`` nodes, ``image_width``,
  ``image_height`` (optional; without them the frame-size check is skipped), and an optional
  ``distortion_model``/``fisheye`` flag.
* ROS ``camera_info`` YAML: ``camera_matrix: {rows, cols, data}``, ``distortion_model``
  (``plumb_bob``, ``rational_polynomial`` or ``equidistant``), ``distortion_coefficients``.

OpenCV's reader is used for both (ROS files lack the ``%YAML`` header, so one is prepended), so
no YAML library is needed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from landing_target.errors import ConfigError, opencv_reason
from landing_target.fileio import MB, read_regular_file
from landing_target.model.camera import PINHOLE_COEFF_COUNTS, CameraModel, LensModel

MAX_CALIBRATION_BYTES = 1 * MB
# What a real camera can have; beyond these the pose solvers overflow or divide by nothing.
FOCAL_RANGE_PX = (1.0, 1e6)
MAX_ABS_DISTORTION = 1000.0
MAX_IMAGE_SIDE_PX = 65536


def _open(path: Path) -> Any:
    try:
        raw = read_regular_file(path, MAX_CALIBRATION_BYTES)
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read calibration file: {exc.strerror}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), "", f"not UTF-8 text (byte {exc.start})") from exc
    if "\0" in text:
        raise ConfigError(str(path), "", "holds a NUL byte: not a YAML/JSON calibration")
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
    stripped = text.lstrip()
    if stripped.startswith("{"):
        flags |= cv2.FILE_STORAGE_FORMAT_JSON
    elif not stripped.startswith("%YAML"):
        text = "%YAML:1.0\n---\n" + text
    try:
        fs = cv2.FileStorage(text, flags)
    except Exception as exc:  # cv2.error, or SystemError wrapping it (TAB, truncated, deep nesting)
        raise ConfigError(str(path), "", f"not a readable YAML/JSON calibration ({opencv_reason(exc)})") from exc
    if not fs.isOpened():
        raise ConfigError(str(path), "", "not a readable YAML/JSON calibration")
    return fs


# Single-channel element types OpenCV writes for a matrix ("d" in every calibration file).
_MATRIX_TYPES = ("u", "c", "w", "s", "i", "f", "d")


def _numbers(node: Any, file: str, key: str) -> list[float] | None:
    """The numbers of a matrix node: an !!opencv-matrix, a {rows, cols, data} map or a list.

    Read element by element, never through ``FileNode.mat()``: OpenCV's matrix reader aborts
    the whole process on some malformed nodes (seen under fuzzing), where a Python check can
    name the key instead.
    """
    try:
        if node is None or node.empty():
            return None
        data = node.getNode("data") if node.isMap() else node
        if data.empty() or not data.isSeq():
            return None
        if node.isMap() and not node.getNode("dt").empty():
            dt_node = node.getNode("dt")
            dt = dt_node.string() if dt_node.isString() else ""
            if dt not in _MATRIX_TYPES:
                allowed = ", ".join(_MATRIX_TYPES)
                raise ConfigError(file, key, f"dt {dt!r} is not a one-channel element type ({allowed})")
        count = data.size()
        if count > 1000:
            raise ConfigError(file, key, f"{count} numbers: not a camera matrix or distortion vector")
        values = []
        for i in range(count):
            item = data.at(i)
            if not (item.isInt() or item.isReal()):
                raise ConfigError(file, key, f"entry {i} of the data is not a number")
            values.append(float(item.real()))
        if node.isMap():
            for side in ("rows", "cols"):
                n = node.getNode(side)
                if not n.empty() and not (n.isInt() and 0 < n.real() <= 1000):
                    raise ConfigError(file, key, f"{side} is not a positive integer")
            rows, cols = node.getNode("rows"), node.getNode("cols")
            if not rows.empty() and not cols.empty() and int(rows.real()) * int(cols.real()) != len(values):
                raise ConfigError(
                    file, key,
                    f"rows x cols = {int(rows.real())} x {int(cols.real())} but the data has {len(values)} numbers",
                )  # fmt: skip
    except ConfigError:
        raise
    except Exception as exc:  # anything else OpenCV's node access raises
        raise ConfigError(file, key, f"not a readable matrix ({opencv_reason(exc)})") from exc
    return values


def load_calibration(path: Path) -> CameraModel:
    """Load a calibration file; raise :class:`ConfigError` naming the bad key."""
    fs = _open(path)
    file = str(path)
    try:
        return _read_model(fs, file)
    except ConfigError:
        raise
    except Exception as exc:  # a node OpenCV's parser accepted but cannot look up
        raise ConfigError(file, "", f"not a readable YAML/JSON calibration ({opencv_reason(exc)})") from exc
    finally:
        fs.release()


def _read_model(fs: Any, file: str) -> CameraModel:
    k = _numbers(fs.getNode("camera_matrix"), file, "camera_matrix")
    if k is None:
        k = _numbers(fs.getNode("K"), file, "K")
    if k is None or len(k) != 9:
        raise ConfigError(file, "camera_matrix", "missing or not a 3x3 matrix")
    kmat = np.array(k, dtype=np.float64).reshape(3, 3)
    width = _int_node(fs, "image_width", file)
    height = _int_node(fs, "image_height", file)
    lo, hi = FOCAL_RANGE_PX
    if not np.all(np.isfinite(kmat)) or not (lo <= kmat[0, 0] <= hi and lo <= kmat[1, 1] <= hi):
        raise ConfigError(
            file, "camera_matrix", f"focal lengths must be finite and in [{lo:g}, {hi:g}] px, got {k[0]:g}, {k[4]:g}"
        )
    if abs(kmat[2, 2] - 1.0) > 1e-9 or kmat[1, 0] != 0 or kmat[2, 0] != 0 or kmat[2, 1] != 0:
        raise ConfigError(file, "camera_matrix", f"not an upper-triangular camera matrix: {k}")
    if abs(kmat[0, 1]) > kmat[0, 0]:
        raise ConfigError(file, "camera_matrix", f"skew {kmat[0, 1]:g} is larger than the focal length")
    for value, size, axis in ((kmat[0, 2], width, "cx"), (kmat[1, 2], height, "cy")):
        span = size if size else MAX_IMAGE_SIDE_PX
        if not -span <= value <= 2 * span:
            raise ConfigError(
                file, "camera_matrix", f"principal point {axis} = {value:g} px is far outside the image (0..{span})"
            )

    d = _numbers(fs.getNode("distortion_coefficients"), file, "distortion_coefficients")
    if d is None:
        d = _numbers(fs.getNode("D"), file, "D")
    if d is None:
        d = [0.0] * 5
    model_node = fs.getNode("distortion_model")
    model_name = model_node.string() if not model_node.empty() else ""
    fisheye_node = fs.getNode("fisheye")
    lens: LensModel = "pinhole"
    if model_name in ("equidistant", "fisheye", "kannala_brandt") or (
        not fisheye_node.empty() and fisheye_node.real() != 0
    ):
        lens = "fisheye"
    elif model_name not in ("", "plumb_bob", "rational_polynomial", "pinhole", "radtan"):
        raise ConfigError(
            file,
            "distortion_model",
            f"{model_name!r} is not one of plumb_bob, rational_polynomial, equidistant, fisheye",
        )
    if lens == "fisheye":
        if len(d) != 4:
            raise ConfigError(file, "distortion_coefficients", f"the fisheye model needs 4 coefficients, got {len(d)}")
    else:
        # Trailing zeros beyond a valid count are common in ROS files (plumb_bob with 8).
        if len(d) not in PINHOLE_COEFF_COUNTS:
            raise ConfigError(
                file,
                "distortion_coefficients",
                f"{len(d)} coefficients; the pinhole model takes 4, 5, 8, 12 or 14",
            )
    dist = np.array(d, dtype=np.float64)
    if not np.all(np.isfinite(dist)):
        raise ConfigError(file, "distortion_coefficients", f"non-finite values: {d}")
    if np.any(np.abs(dist) > MAX_ABS_DISTORTION):
        raise ConfigError(
            file, "distortion_coefficients", f"coefficients must be within +-{MAX_ABS_DISTORTION:g}, got {d}"
        )
    return CameraModel(kmat, dist, width, height, lens, source=file)


def _int_node(fs: Any, key: str, file: str) -> int:
    node = fs.getNode(key)
    if node.empty():
        return 0
    if not (node.isInt() or node.isReal()):
        raise ConfigError(file, key, f"expected a positive integer, got {_show_node(node)}")
    value = node.real()
    if not math.isfinite(value) or value != int(value) or not 0 < value <= MAX_IMAGE_SIDE_PX:
        raise ConfigError(file, key, f"expected a positive integer up to {MAX_IMAGE_SIDE_PX}, got {value}")
    return int(value)


def _show_node(node: Any) -> str:
    if node.isString():
        return repr(node.string()[:40])
    return "a map" if node.isMap() else "a list" if node.isSeq() else "no value"


def calibration_to_dict(model: CameraModel) -> dict[str, Any]:
    """A JSON-friendly description (used in recordings' metadata)."""
    return {
        "image_width": model.width_px,
        "image_height": model.height_px,
        "camera_matrix": model.camera_matrix.tolist(),
        "distortion_coefficients": model.dist_coeffs.tolist(),
        "distortion_model": "fisheye" if model.lens == "fisheye" else "pinhole",
    }


def calibration_from_dict(data: dict[str, Any], source: str) -> CameraModel:
    try:
        lens: LensModel = "fisheye" if data.get("distortion_model") == "fisheye" else "pinhole"
        return CameraModel(
            np.array(data["camera_matrix"], dtype=np.float64).reshape(3, 3),
            np.array(data["distortion_coefficients"], dtype=np.float64).ravel(),
            int(data["image_width"]),
            int(data["image_height"]),
            lens,
            source=source,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(source, "calibration", f"malformed calibration entry ({exc})") from exc


def write_calibration(model: CameraModel, path: Path, extra: dict[str, float] | None = None) -> None:
    """Write OpenCV FileStorage YAML (the format :func:`load_calibration` reads first)."""
    fmt = cv2.FILE_STORAGE_FORMAT_JSON if path.suffix.lower() == ".json" else 0
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | fmt)
    try:
        fs.write("image_width", model.width_px)
        fs.write("image_height", model.height_px)
        fs.write("camera_matrix", model.camera_matrix)
        fs.write("distortion_coefficients", model.dist_coeffs.reshape(1, -1))
        fs.write("distortion_model", "fisheye" if model.lens == "fisheye" else "plumb_bob")
        for key, value in (extra or {}).items():
            fs.write(key, float(value))
    finally:
        fs.release()


def dump_json(model: CameraModel) -> str:
    return json.dumps(calibration_to_dict(model))

"""Marker dictionaries: OpenCV's predefined ones by name, or a custom dictionary file.

A custom file is OpenCV's ``readDictionary`` format (``nmarkers``, ``markersize``,
``maxCorrectionBits`` optional, ``marker_0`` ... as bit strings), as written by
``cv2.aruco.Dictionary.writeDictionary``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from landing_target.errors import ConfigError, opencv_reason
from landing_target.fileio import MB, read_regular_file
from landing_target.types import ImageU8


def predefined_names() -> tuple[str, ...]:
    """Every predefined dictionary name this OpenCV build knows (upper-case spelling)."""
    names = {n for n in dir(cv2.aruco) if n.startswith("DICT_")}
    # OpenCV exports both DICT_APRILTAG_36h11 and DICT_APRILTAG_36H11; keep one spelling.
    return tuple(sorted(n for n in names if n == n.upper() or n.upper() not in names))


MAX_DICTIONARY_BYTES = 4 * MB


def load_dictionary(name: str | None, file: Path | None, config_file: str = "") -> cv2.aruco.Dictionary:
    """Build the dictionary object once (it is reused for every frame)."""
    if file is not None:
        return _read_dictionary_file(file)
    assert name is not None
    known = predefined_names()
    # Only the DICT_* constants: "GridBoard" or "__doc__" are attributes of cv2.aruco too.
    candidates = [n for n in known if n.upper() == name.upper()]
    if not candidates:
        raise ConfigError(
            config_file,
            "board.dictionary",
            f"{name!r} is not a predefined dictionary; known: {', '.join(known)}",
        )
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, candidates[0]))


def _read_dictionary_file(file: Path) -> cv2.aruco.Dictionary:
    where = str(file)
    try:
        raw = read_regular_file(file, MAX_DICTIONARY_BYTES)
        text = raw.decode("utf-8")
    except OSError as exc:
        raise ConfigError(where, "", f"cannot read dictionary file: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(where, "", f"not UTF-8 text (byte {exc.start})") from exc
    if "\0" in text or not text.strip():
        raise ConfigError(where, "", "not a dictionary file (empty or binary)")
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
    if text.lstrip().startswith("{"):
        flags |= cv2.FILE_STORAGE_FORMAT_JSON
    elif not text.lstrip().startswith("%YAML"):
        text = "%YAML:1.0\n---\n" + text
    d = cv2.aruco.Dictionary()
    try:
        fs = cv2.FileStorage(text, flags)
        try:
            ok = fs.isOpened() and d.readDictionary(fs.root())
        finally:
            fs.release()
    except Exception as exc:  # cv2.error, or the SystemError wrapping it
        raise ConfigError(where, "", f"not a readable dictionary file ({opencv_reason(exc)})") from exc
    if not ok or d.bytesList is None or len(d.bytesList) == 0:
        raise ConfigError(where, "", "not a dictionary file (needs nmarkers, markersize, marker_N)")
    if not 3 <= int(d.markerSize) <= 16:
        raise ConfigError(where, "markersize", f"{int(d.markerSize)} is out of range [3, 16]")
    return d


def dictionary_size(d: cv2.aruco.Dictionary) -> int:
    return int(d.bytesList.shape[0])


def marker_bits(d: cv2.aruco.Dictionary, marker_id: int) -> ImageU8:
    """The marker's inner bit matrix (markerSize x markerSize, 1 = white), no border."""
    bits = cv2.aruco.Dictionary.getBitsFromByteList(d.bytesList[marker_id : marker_id + 1], d.markerSize)
    return np.asarray(bits, dtype=np.uint8).reshape(d.markerSize, d.markerSize)

"""Marker dictionaries: OpenCV's predefined ones by name, or a custom dictionary file.

A custom file is OpenCV's ``readDictionary`` format (``nmarkers``, ``markersize``,
``maxCorrectionBits`` optional, ``marker_0`` ... as bit strings), as written by
``cv2.aruco.Dictionary.writeDictionary``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from landing_target.errors import ConfigError
from landing_target.types import ImageU8


def predefined_names() -> tuple[str, ...]:
    """Every predefined dictionary name this OpenCV build knows (upper-case spelling)."""
    names = {n for n in dir(cv2.aruco) if n.startswith("DICT_")}
    # OpenCV exports both DICT_APRILTAG_36h11 and DICT_APRILTAG_36H11; keep one spelling.
    return tuple(sorted(n for n in names if n == n.upper() or n.upper() not in names))


def load_dictionary(name: str | None, file: Path | None, config_file: str = "") -> cv2.aruco.Dictionary:
    """Build the dictionary object once (it is reused for every frame)."""
    if file is not None:
        d = cv2.aruco.Dictionary()
        try:
            fs = cv2.FileStorage(str(file), cv2.FILE_STORAGE_READ)
            ok = fs.isOpened() and d.readDictionary(fs.root())
            fs.release()
        except cv2.error as exc:
            raise ConfigError(str(file), "", f"not a readable dictionary file ({exc.err})") from exc
        if not ok or d.bytesList is None or len(d.bytesList) == 0:
            raise ConfigError(str(file), "", "not a dictionary file (needs nmarkers, markersize, marker_N)")
        return d
    assert name is not None
    key = name.upper().replace("APRILTAG_", "APRILTAG_")
    candidates = [n for n in dir(cv2.aruco) if n.upper() == key]
    if not candidates:
        raise ConfigError(
            config_file,
            "board.dictionary",
            f"{name!r} is not a predefined dictionary; known: {', '.join(predefined_names())}",
        )
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, candidates[0]))


def dictionary_size(d: cv2.aruco.Dictionary) -> int:
    return int(d.bytesList.shape[0])


def marker_bits(d: cv2.aruco.Dictionary, marker_id: int) -> ImageU8:
    """The marker's inner bit matrix (markerSize x markerSize, 1 = white), no border."""
    bits = cv2.aruco.Dictionary.getBitsFromByteList(d.bytesList[marker_id : marker_id + 1], d.markerSize)
    return np.asarray(bits, dtype=np.uint8).reshape(d.markerSize, d.markerSize)

"""Compare a detector with reference detections on a labelled photo corpus.

The corpus layout is the one of ``shared/corpus/real`` (see its MANIFEST.md): a
``reference_detections.json`` with, per image or video frame, OpenCV's detections (id and
corners), and optionally hand-labelled visible ids. Used by the tests and by
``benchmarks/corpus_report.py``; also handy to check a detector configuration on your own
labelled photos.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from landing_target.camera.sources import read_gray
from landing_target.config.model import DetectorConfig
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.types import FloatArray, MarkerDetection
from landing_target.vision.detect import Detector, make_detector


@dataclass(frozen=True)
class ReferenceMarker:
    marker_id: int
    corners_px: FloatArray


@dataclass(frozen=True)
class ReferenceFrame:
    file: str
    frame: int | None  # None for a still image
    dictionary: str
    markers: tuple[ReferenceMarker, ...]


@dataclass
class FrameComparison:
    file: str
    frame: int | None
    reference_ids: set[int]
    found_ids: set[int]
    missed: list[int] = field(default_factory=list)
    corner_errors_px: dict[int, float] = field(default_factory=dict)
    extra_ids: set[int] = field(default_factory=set)


def load_reference(corpus: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((corpus / "reference_detections.json").read_text(encoding="utf-8"))
    return data


def hand_labels(corpus: Path) -> dict[str, set[int]]:
    """Hand-labelled visible ids of the swatbotics mapping images, keyed by corpus file name."""
    out: dict[str, set[int]] = {}
    path = corpus / "third_party_reference" / "swat_mapping_feb_2014_groundtruth_ids.txt"
    if not path.exists():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        if not parts:
            continue
        stem = parts[0].rsplit(".", 1)[0]
        out[f"images/swat_tag36h11_mapping_{stem}.jpg"] = {int(p) for p in parts[1:]}
    return out


def _markers(entry: dict[str, Any]) -> tuple[ReferenceMarker, ...]:
    return tuple(
        ReferenceMarker(int(m["id"]), np.asarray(m["corners"], dtype=np.float64).reshape(4, 2))
        for m in entry.get("markers", [])
    )


def reference_frames(corpus: Path, videos: bool = True) -> Iterator[ReferenceFrame]:
    ref = load_reference(corpus)
    for file, entry in sorted(ref["files"].items()):
        if entry.get("kind") == "video":
            if not videos:
                continue
            for fr in entry["frames"]:
                yield ReferenceFrame(file, int(fr["frame"]), entry["dictionary"], _markers(fr))
        else:
            yield ReferenceFrame(file, None, entry["dictionary"], _markers(entry))


# Sheets and boards whose full id sets MANIFEST.md documents (OpenCV's reference does not
# list them in full), by file-name prefix.
DOCUMENTED_IDS: dict[str, frozenset[int]] = {
    "aruco1_chessboard": frozenset(range(0, 72, 4)),
    "aruco1_hrm4x4": frozenset(range(16)),
    "swat_tag36h11_clipboard": frozenset(range(30)),
    "dc_charuco_5x5_4x4_50": frozenset(range(12)),
    "ocv_charuco_5x7": frozenset(range(17)),
}


def scene_of(file: str) -> str:
    """The scene a corpus file shows: its name's first three words (``swat_tag36h11_mapping``)."""
    return "_".join(Path(file).name.split("_")[:3])


def scene_ids(corpus: Path) -> dict[str, set[int]]:
    """Every id known to be in each scene: what the reference found in any of its files, plus
    the documented sheets and boards. A looser test of "no false ids" than :func:`known_ids`,
    which is per file."""
    out: dict[str, set[int]] = {}
    for file, entry in load_reference(corpus)["files"].items():
        ids = out.setdefault(scene_of(file), set())
        if entry.get("kind") == "video":
            ids.update(int(m["id"]) for fr in entry["frames"] for m in fr.get("markers", []))
        else:
            ids.update(int(m["id"]) for m in entry.get("markers", []))
    for scene, ids in out.items():
        for prefix, documented in DOCUMENTED_IDS.items():
            if scene.startswith(prefix) or prefix.startswith(scene):
                ids.update(documented)
    return out


def known_ids(corpus: Path) -> dict[str, set[int]]:
    """Ids known to be in each file besides OpenCV's detections: hand labels, every id the
    reference found anywhere in the same video, and the ids of the documented boards."""
    out = {k: set(v) for k, v in hand_labels(corpus).items()}
    ref = load_reference(corpus)
    for file, entry in ref["files"].items():
        if entry.get("kind") == "video":
            out[file] = {int(m["id"]) for fr in entry["frames"] for m in fr.get("markers", [])}
    for file in ref["files"]:
        name = file.split("/", 1)[1]
        for prefix, ids_known in DOCUMENTED_IDS.items():
            if name.startswith(prefix):
                out.setdefault(file, set()).update(ids_known)
    for board, prefix in (
        ("aruco1_chessboardinfo_meters.yml", "aruco1_chessboard"),
        ("aruco1_board_meters.yml", "aruco1_board"),
    ):
        path = corpus / "boards" / board
        if not path.exists():
            continue
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        ids: set[int] = set()
        node = fs.getNode("aruco_bc_markers")
        for i in range(node.size()):
            ids.add(int(node.at(i).getNode("id").real()))
        fs.release()
        for file in ref["files"]:
            if file.split("/", 1)[1].startswith(prefix):
                out.setdefault(file, set()).update(ids)
    return out


def detector_for(corpus: Path, dictionary: str, config: DetectorConfig) -> Detector:
    """A detector for one corpus dictionary (a predefined name or a dicts/*.yml file)."""
    if dictionary.endswith((".yml", ".yaml", ".json")):
        board = BoardSpec(dictionary, corpus / dictionary, (), "markers")
    else:
        board = BoardSpec(dictionary, None, (), "markers")
    return make_detector(config, board)


def compare(
    ref: ReferenceFrame, found: tuple[MarkerDetection, ...], allowed_ids: set[int] | None = None
) -> FrameComparison:
    """Match detections to the reference by id; an id is *extra* when neither the reference
    nor ``allowed_ids`` (hand labels, the board's ids) lists it."""
    found_ids = {d.marker_id for d in found}
    ref_ids = {m.marker_id for m in ref.markers}
    cmp = FrameComparison(ref.file, ref.frame, ref_ids, found_ids)
    for k, m in enumerate(ref.markers):
        # Ids can repeat in one image (ChArUco diamonds): match the nearest detection of that id.
        same = [d for d in found if d.marker_id == m.marker_id]
        if not same:
            cmp.missed.append(m.marker_id)
            continue
        err = min(float(np.linalg.norm(d.corners_px - m.corners_px, axis=1).max()) for d in same)
        key = m.marker_id if m.marker_id not in cmp.corner_errors_px else -(k + 1)
        cmp.corner_errors_px[key] = err
    cmp.extra_ids = found_ids - ref_ids - (allowed_ids or set())
    return cmp


def iter_video_gray(path: Path) -> Iterator[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                return
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    finally:
        cap.release()


def image_gray(corpus: Path, file: str) -> np.ndarray:
    """The image as the reference saw it: decoded to BGR, then converted to grey the way
    ``ArucoDetector`` converts a colour input (decoding straight to grey gives slightly
    different pixels, and on the hardest images different detections; see MANIFEST.md)."""
    bgr = cv2.imread(str(corpus / file), cv2.IMREAD_COLOR)
    if bgr is None:
        image, _ = read_gray(corpus / file)
        return image
    return np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)


BoardCorners = dict[int, FloatArray]  # marker id -> 4x3 corners, metres


# Boards photographed in the corpus, for judging corners by how well they fit a rigid board.


def aruco1_board(path: Path) -> BoardCorners:
    """An ArUco-1 board file (``aruco_bc_markers``: id and four 3-D corners each)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    node = fs.getNode("aruco_bc_markers")
    out: BoardCorners = {}
    for k in range(node.size()):
        item = node.at(k)
        corners = item.getNode("corners")
        out[int(item.getNode("id").real())] = np.array(
            [[corners.at(i).at(j).real() for j in range(3)] for i in range(4)]
        )
    return out


def charuco_board() -> BoardCorners:
    """OpenCV's tutorial ChArUco board: 5x7 squares of 40 mm, markers of 20 mm, DICT_6X6_250."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    b = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, d)
    ids = np.asarray(b.getIds()).ravel()
    return {int(i): np.asarray(o, dtype=np.float64).reshape(4, 3) for i, o in zip(ids, b.getObjPoints(), strict=True)}


def board_rms_px(found: dict[int, np.ndarray], board: BoardCorners, camera: CameraModel) -> float | None:
    """RMS reprojection error of the best board pose through ``found``'s corners. The board
    files' corner order may start at another corner than OpenCV's: all four are tried."""
    ids = [i for i in found if i in board]
    if len(ids) < 3:
        return None
    img = np.concatenate([found[i] for i in ids]).astype(np.float64)
    best = None
    for shift in range(4):
        obj = np.concatenate([np.roll(board[i], shift, axis=0) for i in ids]).astype(np.float64)
        _, rv, tv = cv2.solvePnP(obj, img, camera.camera_matrix, camera.dist_coeffs, flags=cv2.SOLVEPNP_SQPNP)
        rv, tv = cv2.solvePnPRefineLM(obj, img, camera.camera_matrix, camera.dist_coeffs, rv, tv)
        proj, _ = cv2.projectPoints(obj, rv, tv, camera.camera_matrix, camera.dist_coeffs)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
        best = rms if best is None else min(best, rms)
    return best

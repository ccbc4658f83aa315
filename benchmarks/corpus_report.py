"""Our detector against OpenCV's reference detections on ../shared/corpus/real.

Prints, per image (and summed over video frames): reference markers found with the same id,
the worst corner difference, ids not in the image, and the hand-labelled swatbotics recall of
ours against OpenCV's default detector.

    python benchmarks/corpus_report.py [--corpus PATH]
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import cv2

from landing_target.config.model import DetectorConfig
from landing_target.corpus import (
    compare,
    detector_for,
    hand_labels,
    image_gray,
    iter_video_gray,
    known_ids,
    reference_frames,
)

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--corpus", type=Path, default=ROOT.parent / "shared" / "corpus" / "real")
    args, _ = ap.parse_known_args()
    corpus: Path = args.corpus
    if not (corpus / "reference_detections.json").exists():
        print(f"no corpus at {corpus}")
        return 1
    config = DetectorConfig(corner_refinement=sys.argv[1] if len(sys.argv) > 1 else "lines")
    labels = hand_labels(corpus)
    allowed = known_ids(corpus)
    detectors: dict[str, object] = {}
    per_file: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])  # ref, found, extra
    worst: dict[str, float] = defaultdict(float)
    videos: dict[str, object] = {}
    total_ref = total_found = total_extra = 0
    for ref in reference_frames(corpus):
        det = detectors.get(ref.dictionary)
        if det is None:
            det = detectors[ref.dictionary] = detector_for(corpus, ref.dictionary, config)
        if ref.frame is None:
            det.reset()  # type: ignore[attr-defined]
            image = image_gray(corpus, ref.file)
        else:
            it = videos.get(ref.file)
            if it is None:
                det.reset()  # type: ignore[attr-defined]
                it = videos[ref.file] = iter_video_gray(corpus / ref.file)
            image = next(it)  # type: ignore[call-overload]
        found = det.detect(image)  # type: ignore[attr-defined]
        c = compare(ref, found, allowed.get(ref.file))
        row = per_file[ref.file]
        row[0] += len(ref.markers)
        row[1] += len(c.corner_errors_px)
        row[2] += len(c.extra_ids)
        total_ref += len(ref.markers)
        total_found += len(c.corner_errors_px)
        total_extra += len(c.extra_ids)
        if c.corner_errors_px:
            worst[ref.file] = max(worst[ref.file], max(c.corner_errors_px.values()))
    print(f"{'file':<58}{'ref':>6}{'found':>7}{'extra':>6}{'worst px':>10}")
    for file, (n_ref, n_found, n_extra) in sorted(per_file.items()):
        flag = "" if n_found == n_ref and n_extra == 0 and worst[file] <= 1.5 else "  <--"
        print(f"{file:<58}{n_ref:>6}{n_found:>7}{n_extra:>6}{worst[file]:>10.2f}{flag}")
    print(f"\nreference markers found with the same id: {total_found}/{total_ref}; ids not in the image: {total_extra}")

    # Hand-labelled swatbotics tags: ours against OpenCV's default detector.
    d36 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    default = cv2.aruco.ArucoDetector(d36, cv2.aruco.DetectorParameters())
    ours = detector_for(corpus, "DICT_APRILTAG_36h11", config)
    n_lab = n_ours = n_def = 0
    print(f"\n{'swatbotics image':<44}{'labelled':>9}{'ours':>6}{'opencv':>8}")
    for file, ids in sorted(labels.items()):
        if not (corpus / file).exists():
            continue
        img = image_gray(corpus, file)
        ours.reset()
        got = {d.marker_id for d in ours.detect(img)}
        bgr = cv2.imread(str(corpus / file), cv2.IMREAD_COLOR)
        _, did, _ = default.detectMarkers(bgr)
        got_def = set() if did is None else {int(i) for i in did.ravel()}
        n_lab += len(ids)
        n_ours += len(ids & got)
        n_def += len(ids & got_def)
        false = (got - ids) | (got_def - ids)
        print(
            f"{file:<44}{len(ids):>9}{len(ids & got):>6}{len(ids & got_def):>8}"
            + (f"  false: {sorted(false)}" if false else "")
        )
    print(f"hand-labelled tags found: ours {n_ours}/{n_lab}, OpenCV default {n_def}/{n_lab}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

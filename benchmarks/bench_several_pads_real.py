"""Several pads on a real video (issue 15, item 4): the aruco1 chessboard video of the shared
corpus with its 18 markers split into two pads, "top" and "bottom" (each with its origin at its
markers' centroid), played as a sequence through the daemon's pipeline. For each pad chosen in
turn: in how many frames it had a pose, in how many the other pad's markers were in view (and
ignored), and how far its landing point is from where the whole board's pose puts that pad's
centre (median and p95, % of the range). Run from the project root:

    nice -n 10 .venv/bin/python benchmarks/bench_several_pads_real.py [--frames N]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from landing_target.camera.calibration import load_calibration, write_calibration  # noqa: E402
from landing_target.camera.sources import VideoFileSource  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.corpus import aruco1_board  # noqa: E402
from landing_target.replay import replay  # noqa: E402

REAL = ROOT.parent / "shared" / "corpus" / "real"
VIDEO = REAL / "videos" / "aruco1_chessboard_original.avi"


def configs(folder: Path) -> tuple[Path, dict[str, Path], dict[str, np.ndarray]]:
    write_calibration(load_calibration(REAL / "calib" / "aruco1_chessboard_intrinsics.yml"), folder / "real.yaml")
    board = aruco1_board(REAL / "boards" / "aruco1_chessboardinfo_meters.yml")
    items = {}
    for marker_id, c in sorted(board.items()):
        centre = c.mean(axis=0)
        items[marker_id] = (float(centre[0]), -float(centre[1]), float(np.linalg.norm(c[1] - c[0])))
    groups = {"top": [i for i, v in items.items() if v[1] >= 0], "bottom": [i for i, v in items.items() if v[1] < 0]}
    origins = {k: np.array([np.mean([items[i][0] for i in ids]), np.mean([items[i][1] for i in ids]), 0.0])
               for k, ids in groups.items()}  # fmt: skip

    def markers(table: str, ids: list[int], origin: np.ndarray) -> str:
        return "".join(
            f"\n[[{table}]]\nid = {i}\ncenter_m = [{items[i][0] - origin[0]:.5f}, {items[i][1] - origin[1]:.5f}]\n"
            f"size_m = {items[i][2]:.5f}\n"
            for i in ids
        )

    head = '[camera]\ncalibration = "real.yaml"\n\n[board]\ndictionary = "DICT_ARUCO_ORIGINAL"\n'
    tail = '\n[detector]\nbackend = "opencv"\n'
    whole = folder / "whole.toml"
    whole.write_text(head + markers("board.markers", sorted(items), np.zeros(3)) + tail)
    split = {}
    for chosen in ("top", "bottom"):
        text = head + markers("board.markers", groups["top"], origins["top"])
        text += f'\n[landing]\nboard_name = "top"\npad = "{chosen}"\n\n[[landing.pads]]\nname = "bottom"\n'
        text += markers("landing.pads.markers", groups["bottom"], origins["bottom"]) + tail
        split[chosen] = folder / f"{chosen}.toml"
        split[chosen].write_text(text)
    return whole, split, origins


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=149)
    args = ap.parse_args()
    if not VIDEO.is_file():
        print(f"{VIDEO}: not here; nothing to measure")
        return 0
    with tempfile.TemporaryDirectory(prefix="lt-pads-real-") as tmp:
        whole_cfg, split, origins = configs(Path(tmp))
        whole = list(itertools.islice(replay(load_config(whole_cfg), VideoFileSource(VIDEO)), args.frames))
        print(f"{VIDEO.name}: {len(whole)} frames, the whole board posed in {sum(r.pose is not None for r in whole)}")
        for chosen, path in split.items():
            cfg = load_config(path)
            ids = cfg.pad_set.pad(chosen).board.ids  # type: ignore[union-attr]
            res = list(itertools.islice(replay(cfg, VideoFileSource(VIDEO)), args.frames))
            rel = []
            wrong = sum(bool(r.target is not None and set(r.target.marker_ids) - ids) for r in res)
            for a, b in zip(whole, res, strict=True):
                if a.pose is None or b.pose is None:
                    continue
                r, _ = cv2.Rodrigues(a.pose.rvec)
                expect = r @ origins[chosen] + a.pose.tvec_m
                rel.append(100 * float(np.linalg.norm(b.pose.tvec_m - expect)) / float(np.linalg.norm(expect)))
            other = sum(bool(r.other_pad_ids) for r in res)
            print(f"pad {chosen:6s} ({len(ids)} markers): pose in {sum(r.target is not None for r in res)} frames, "
                  f"the other pad in view in {other}, poses using another pad's marker {wrong}; "
                  f"landing point against the whole board's: median {np.median(rel):.3f} %, "
                  f"p95 {np.percentile(rel, 95):.3f} % of the range over {len(rel)} frames")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The native detector's stages, each a pure function of its inputs.

Image coordinates are OpenCV's (x right, y down, origin at the centre of the top-left pixel).
A *quad* is a 4x2 float64 array of corners, clockwise as seen in the image (x right, y down);
a batch of quads is Qx4x2. The *canonical grid* of a marker with ``cells`` cells across
(its bits plus the one-cell black border) puts the marker on [0, 1]^2: u runs from corner 0
to corner 1, v from corner 0 to corner 3. The sampled grid adds one ring of cells outside the
marker (the white quiet zone), so it is ``cells + 2`` cells across.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray, ImageU8
from landing_target.vision.native.codebook import Codebook, decode
from landing_target.vision.tracked import unit_square_homographies as square_to_quad  # one implementation, shared

BoolArray = npt.NDArray[np.bool_]
F32 = npt.NDArray[np.float32]

# OpenCV's aruco default: an edge pixel is "dark" when 7 grey levels below its window's mean.
THRESHOLD_C = 7.0


def gaussian_blur(image: ImageU8, sigma_px: float) -> ImageU8:
    """Optional denoising before thresholding; ``sigma_px <= 0`` returns the image unchanged."""
    if sigma_px <= 0.0:
        return image
    # A 3x3 kernel holds a Gaussian of sigma <= 1 to within a few percent, at a third of the
    # cost of the kernel OpenCV picks by default.
    k = 3 if sigma_px <= 1.0 else 2 * int(np.ceil(2.5 * sigma_px)) + 1
    return np.asarray(cv2.GaussianBlur(image, (k, k), sigma_px), dtype=np.uint8)


def threshold_window_px(expected_side_px: float, cells: int, window_cells: float = 3.0) -> int:
    """Adaptive-threshold window (odd, px) for markers of about ``expected_side_px`` and larger.

    The window must reach across the black border cell into the white quiet zone of the
    smallest marker, or the border's pixels are compared with a black neighbourhood and come
    out white; a few cells is enough. Larger markers keep a closed dark ring along their outer
    edge for any window, so one window (one threshold pass, unlike OpenCV's several) serves
    every marker at least this large.
    """
    w = round(window_cells * max(expected_side_px, 1.0) / max(cells, 1))
    # Below 7 px the dark ring along a large marker's soft edge gets thin enough to break.
    w = int(np.clip(w, 7, 61))
    return w if w % 2 == 1 else w + 1


def adaptive_threshold(image: ImageU8, window_px: int, c: float = THRESHOLD_C) -> ImageU8:
    """Binary image, 255 where a pixel is darker than its ``window_px`` box mean by ``c``."""
    return np.asarray(
        cv2.adaptiveThreshold(image, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, window_px, c),
        dtype=np.uint8,
    )


@dataclass(frozen=True)
class QuadFilter:
    """What a contour must look like to be a marker candidate (all lengths in pixels).

    ``approx_rate`` is approxPolyDP's tolerance as a fraction of the contour's perimeter;
    ``min_side_ratio`` bounds how oblique or elongated a quad may be; ``min_border_px`` keeps
    quads off the image edge, where a marker may be cut.
    """

    min_side_px: float
    max_side_px: float
    min_side_ratio: float = 0.2
    approx_rate: float = 0.03
    min_border_px: float = 2.0


def find_quads(binary: ImageU8, f: QuadFilter) -> FloatArray:
    """Convex quadrilaterals among the contours of ``binary``, Qx4x2, clockwise in the image.

    Every contour is kept (``RETR_LIST``): a marker on a white sheet lying on a dark floor is a
    hole in the floor's blob, and an embedded marker is a hole inside its host marker.
    """
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    h, w = binary.shape[:2]
    min_len = 4.0 * f.min_side_px
    max_len = 4.0 * f.max_side_px
    found = []
    for c in contours:
        n = len(c)
        if n < min_len or n > max_len:
            continue
        approx = cv2.approxPolyDP(c, f.approx_rate * n, True)
        if len(approx) == 4 and cv2.isContourConvex(approx):
            found.append(approx)
    if not found:
        return np.zeros((0, 4, 2))
    # The geometric tests, on all quads at once.
    q = np.concatenate(found).reshape(-1, 4, 2).astype(np.float64)
    sides = np.linalg.norm(q - q[:, [1, 2, 3, 0]], axis=2)
    shortest = sides.min(axis=1)
    b = f.min_border_px
    keep = (shortest >= f.min_side_px) & (shortest >= f.min_side_ratio * sides.max(axis=1))
    keep &= (q[..., 0].min(axis=1) >= b) & (q[..., 1].min(axis=1) >= b)
    keep &= (q[..., 0].max(axis=1) <= w - 1 - b) & (q[..., 1].max(axis=1) <= h - 1 - b)
    return make_clockwise(q[keep])


def make_clockwise(quads: FloatArray) -> FloatArray:
    """Reorder each quad so its corners run clockwise in the image (x right, y down)."""
    q = np.array(quads, dtype=np.float64)
    d1 = q[:, 1] - q[:, 0]
    d2 = q[:, 2] - q[:, 0]
    ccw = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0
    q[ccw] = q[ccw][:, [0, 3, 2, 1]]
    return q


def sample_offsets(samples_per_cell: int) -> FloatArray:
    """Where in a cell (0..1) samples are taken: evenly spread, clear of the cell's edges
    (OpenCV likewise ignores a margin of each cell, where blur mixes neighbouring cells)."""
    s = samples_per_cell
    return np.asarray((np.arange(s) + 0.5) / s * 0.6 + 0.2, dtype=np.float64)


def sample_grid(cells: int, samples_per_cell: int = 3) -> FloatArray:
    """Homogeneous canonical coordinates (3xP, P = ((cells + 2) * samples_per_cell)^2) of
    every sample :func:`warp_cells` takes, row-major (v rows, u columns); built once per
    dictionary, the same for every frame."""
    g = cells + 2
    off = sample_offsets(samples_per_cell)
    # Canonical coordinate of every sample: cell index -1..cells, then the offset in the cell.
    grid = ((np.arange(g)[:, None] - 1.0 + off[None, :]) / cells).reshape(-1)  # g*s values
    uu, vv = np.meshgrid(grid, grid)  # rows = v, columns = u
    return np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)])


def warp_cells(
    image: ImageU8, quads: FloatArray, cells: int, samples_per_cell: int = 3, grid: FloatArray | None = None
) -> F32:
    """Perspective warp of every quad to the canonical grid, as cell means.

    Returns QxGxG float32 grey levels with G = cells + 2: ring 0 is the quiet zone outside the
    marker, ring 1 its black border, the rest its bits. All candidates are sampled by one
    ``cv2.remap`` call through their square-to-quad homographies. ``grid`` is
    :func:`sample_grid` of ``cells`` and ``samples_per_cell``, when the caller keeps it.
    """
    q = len(quads)
    g = cells + 2
    s = samples_per_cell
    if q == 0:
        return np.zeros((0, g, g), dtype=np.float32)
    pts = sample_grid(cells, s) if grid is None else grid
    hm = square_to_quad(quads)
    img = hm @ pts  # Q x 3 x P
    wz = img[:, 2, :]
    wz = np.where(np.abs(wz) < 1e-9, 1e-9, wz)
    mapx = (img[:, 0, :] / wz).astype(np.float32)
    mapy = (img[:, 1, :] / wz).astype(np.float32)
    out = np.empty((q, (g * s) ** 2), dtype=np.float32)
    # remap's maps are limited to 32767 rows; candidates are rows here.
    step = 30000
    for i in range(0, q, step):
        out[i : i + step] = cv2.remap(
            image,
            mapx[i : i + step],
            mapy[i : i + step],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).astype(np.float32)
    # Cell means: each candidate's samples as a (G*s)x(G*s) image, s x s blocks averaged by an
    # integer-factor area resize (one call, several times cheaper than numpy's mean over two
    # strided axes). remap's row limit above applies to resize's height too.
    means = np.empty((q, g, g), dtype=np.float32)
    rows = 30000 // (g * s)
    for i in range(0, q, rows):
        part = out[i : i + rows].reshape(-1, g * s)
        small = cv2.resize(part, (g, part.shape[0] // s), interpolation=cv2.INTER_AREA)
        means[i : i + rows] = np.asarray(small, dtype=np.float32).reshape(-1, g, g)
    return means


def _ring_cells(g: int, k: int) -> list[int]:
    """Flat indices (row-major in a GxG grid) of ring ``k``'s cells, corners left out."""
    lo, hi = k, g - 1 - k
    side = range(lo + 1, hi)
    return [lo * g + i for i in side] + [hi * g + i for i in side] + [i * g + lo for i in side] + [
        i * g + hi for i in side
    ]


def border_contrast(cell_means: F32) -> FloatArray:
    """Per candidate: median of the quiet-zone ring minus median of the black border ring.

    The rings' corner cells are left out: at a marker's corners a neighbouring marker of a
    chessboard-like layout (or a ChArUco square) may touch the quiet zone.
    """
    g = cell_means.shape[1]
    if len(cell_means) == 0:
        return np.zeros(0)
    flat = cell_means.reshape(len(cell_means), g * g)
    quiet = np.sort(flat[:, _ring_cells(g, 0)], axis=1)
    border = np.sort(flat[:, _ring_cells(g, 1)], axis=1)
    return np.asarray(quiet[:, quiet.shape[1] // 2] - border[:, border.shape[1] // 2], dtype=np.float64)


def otsu_thresholds(values: F32) -> FloatArray:
    """Otsu's threshold of each row of ``values`` (QxM), vectorised over rows."""
    v = np.sort(values.astype(np.float64), axis=1)
    m = v.shape[1]
    cs = np.cumsum(v, axis=1)
    total = cs[:, -1:]
    k = np.arange(1, m)  # number of values in the dark class
    mu0 = cs[:, :-1] / k
    mu1 = (total - cs[:, :-1]) / (m - k)
    between = (k / m) * (1 - k / m) * (mu0 - mu1) ** 2
    best = np.argmax(between, axis=1)
    rows = np.arange(len(v))
    return np.asarray(0.5 * (v[rows, best] + v[rows, best + 1]), dtype=np.float64)


def read_bits(cell_means: F32, min_std: float = 5.0) -> tuple[BoolArray, BoolArray]:
    """Per-cell bits (True = white) of the marker area (border + bits, (G-2)x(G-2)).

    The threshold is Otsu's over the candidate's own cells, so each marker is judged by its own
    black and white levels (shadows, exposure). Candidates whose cells hardly differ
    (standard deviation below ``min_std`` grey levels) cannot hold a marker and are flagged
    invalid.
    """
    inner = cell_means[:, 1:-1, 1:-1]
    q = len(inner)
    if q == 0:
        return np.zeros(inner.shape, dtype=bool), np.zeros(0, dtype=bool)
    flat = inner.reshape(q, -1)
    thr = otsu_thresholds(flat)
    bits = inner > thr[:, None, None].astype(np.float32)
    valid = flat.std(axis=1) >= min_std
    return bits, valid


def border_errors(bits: BoolArray) -> npt.NDArray[np.int64]:
    """White cells in each candidate's black border ring."""
    b = bits
    total = b.sum(axis=(1, 2)) - b[:, 1:-1, 1:-1].sum(axis=(1, 2))
    return np.asarray(total, dtype=np.int64)


# _ROLL[r] reorders 4 corners as np.roll(quad, r, axis=0) does, without its per-call cost.
_ROLL = tuple((np.arange(4) - r) % 4 for r in range(4))


def order_corners(quad: FloatArray, rotation: int) -> FloatArray:
    """Corners in the marker's own order (its top-left first) from a quad whose cells read as
    the marker's bits turned ``rotation`` quarter turns counter-clockwise (``np.rot90``)."""
    return np.asarray(quad[_ROLL[rotation % 4]], dtype=np.float64)


def remove_duplicates(
    ids: npt.NDArray[np.int64], quads: FloatArray, rank: npt.NDArray[np.int64] | None = None
) -> npt.NDArray[np.int64]:
    """Indices of the detections to keep, dropping duplicate and nested candidates.

    Two detections are the same marker when one's centre lies inside the other and their sizes
    are alike (within 2x): the outer and inner contours of one thresholded border ring, or one
    marker found by two passes. The larger (outer) one is kept: its contour follows the
    marker's true outer edge; between candidates of different ``rank`` (the decimation of the
    pass that found them) the lowest rank wins, its corners being the most precise. A much
    smaller marker inside a larger one is kept: that is an embedded marker printed in a host
    marker's cell.
    """
    n = len(ids)
    if n < 2:
        return np.arange(n, dtype=np.int64)
    perim = np.linalg.norm(quads - quads[:, [1, 2, 3, 0]], axis=2).sum(axis=1)
    centre = quads.mean(axis=1)
    r = np.zeros(n, dtype=np.int64) if rank is None else np.asarray(rank, dtype=np.int64)
    order = np.lexsort((-perim, r))
    keep: list[int] = []
    for i in order:
        duplicate = False
        for j in keep:
            if perim[i] * 2.0 < perim[j]:
                continue
            point = (float(centre[i, 0]), float(centre[i, 1]))
            if cv2.pointPolygonTest(quads[j].astype(np.float32), point, False) >= 0:
                duplicate = True
                break
        if not duplicate:
            keep.append(int(i))
    return np.asarray(sorted(keep), dtype=np.int64)


def confirm_markers(
    image: ImageU8,
    quads: FloatArray,
    ids: npt.NDArray[np.int64],
    book: Codebook,
    min_border_contrast: float,
    max_border_errors: int,
    grid: FloatArray | None = None,
) -> tuple[BoolArray, npt.NDArray[np.int64]]:
    """Which quads (Qx4x2, each in its marker's own corner order) hold marker ``ids[i]`` the
    right way round, and the Hamming distance of each read-out.

    The checks a search's candidates get (cell contrast, quiet zone against border, border
    errors, decoding against the whole codebook), so a quad confirmed here is one a search
    would have accepted; another marker, or the right one turned, is not confirmed.
    """
    if len(quads) == 0:
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=np.int64)
    means = warp_cells(image, quads, book.cells, grid=grid)
    bits, valid = read_bits(means)
    ok = valid & (border_contrast(means) >= min_border_contrast) & (border_errors(bits) <= max_border_errors)
    got, rotation, dist = decode(book, bits[:, 1:-1, 1:-1])
    ok &= (got == ids) & (rotation == 0)
    return np.asarray(ok, dtype=bool), dist

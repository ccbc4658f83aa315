"""Decoding read-out bits against a marker dictionary, all four rotations at once.

The codebook is built once per dictionary (and id subset): every marker's bit matrix in its
four quarter turns, packed into 64-bit words (7x7 = 49 bits is the largest dictionary), so a
candidate is decoded by one XOR and popcount against the whole table. OpenCV's dictionary
object is only read for its bytes (``bytesList``) and its correction distance.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.model.dictionaries import marker_bits

U64 = npt.NDArray[np.uint64]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Codebook:
    """Rotation tables of a dictionary.

    ``codes[k, r]`` is marker ``ids[k]``'s bits turned ``r`` quarter turns counter-clockwise
    (``np.rot90(bits, r)``), packed row-major with the first cell in the lowest bit.
    ``max_correction_bits`` is the Hamming distance up to which a read-out is accepted.
    """

    marker_size: int
    ids: I64
    codes: U64
    max_correction_bits: int

    @property
    def cells(self) -> int:
        """Cells across the marker, border included."""
        return self.marker_size + 2


def pack_bits(bits: npt.NDArray[np.bool_] | npt.NDArray[np.uint8]) -> U64:
    """Pack ...xNxN bit matrices (truthy = white) row-major into uint64, first cell lowest."""
    b = np.asarray(bits).astype(np.uint64)
    n = b.shape[-1] * b.shape[-2]
    flat = b.reshape(*b.shape[:-2], n)
    weights = np.left_shift(np.uint64(1), np.arange(n, dtype=np.uint64))
    return np.asarray((flat * weights).sum(axis=-1, dtype=np.uint64), dtype=np.uint64)


def build_codebook(
    dictionary: cv2.aruco.Dictionary, ids: Iterable[int] | None = None, error_correction_rate: float = 0.6
) -> Codebook:
    """The rotation tables for ``ids`` (all of the dictionary's when None).

    The correction distance is the dictionary's ``maxCorrectionBits`` scaled by
    ``error_correction_rate``, as OpenCV's ``errorCorrectionRate`` does.
    """
    size = int(dictionary.markerSize)
    if size * size > 64:
        raise ValueError(f"markers of {size}x{size} bits do not fit the 64-bit codebook")
    n_total = int(dictionary.bytesList.shape[0])
    chosen = sorted(set(range(n_total) if ids is None else (int(i) for i in ids if 0 <= int(i) < n_total)))
    codes = np.zeros((len(chosen), 4), dtype=np.uint64)
    for k, marker_id in enumerate(chosen):
        bits = marker_bits(dictionary, marker_id)
        for r in range(4):
            codes[k, r] = pack_bits(np.rot90(bits, r))
    max_bits = int(np.floor(int(dictionary.maxCorrectionBits) * error_correction_rate))
    return Codebook(size, np.asarray(chosen, dtype=np.int64), codes, max_bits)


def decode(book: Codebook, bits: npt.NDArray[np.bool_]) -> tuple[I64, I64, I64]:
    """Decode Qxnxn inner bit matrices: (id or -1, rotation, Hamming distance) per candidate.

    A read-out is accepted when its nearest code is within the correction distance and no
    other marker is equally near (an even tie cannot be corrected).
    """
    q = len(bits)
    if q == 0 or len(book.ids) == 0:
        empty = np.full(q, -1, dtype=np.int64)
        return empty, np.zeros(q, dtype=np.int64), np.full(q, 10**6, dtype=np.int64)
    words = pack_bits(bits)  # Q
    dist = np.bitwise_count(words[:, None, None] ^ book.codes[None, :, :]).astype(np.int64)  # Q x K x 4
    per_marker = dist.min(axis=2)  # Q x K
    best = per_marker.argmin(axis=1)
    rows = np.arange(q)
    best_d = per_marker[rows, best]
    rotation = dist[rows, best].argmin(axis=1)
    one = per_marker.shape[1] == 1
    second = np.full(q, 10**6) if one else np.partition(per_marker, 1, axis=1)[:, 1]
    ok = (best_d <= book.max_correction_bits) & (second > best_d)
    ids = np.where(ok, book.ids[best], -1)
    i64 = np.int64
    return np.asarray(ids, dtype=i64), np.asarray(rotation, dtype=i64), np.asarray(best_d, dtype=i64)

"""OpenCV's thread policy: the one place it is applied (the default is
:attr:`landing_target.model.detector.DetectorConfig.threads`, declared there once).

OpenCV runs parts of a detection (``ArucoDetector``'s thresholding windows and candidate
stages, ``remap``, ``resize``) on a worker pool of its own, process-wide. Building a detector
applies the configured size, so the daemon, replay, the simulator and the benchmark all run
under the same policy.
"""

from __future__ import annotations

import cv2


def apply_thread_policy(threads: int) -> int:
    """Set OpenCV's worker-thread count (``cv2.setNumThreads``: 0 and 1 both mean no worker
    threads, every call runs on the caller's thread) and return what OpenCV reports."""
    if threads < 0:
        raise ValueError(f"OpenCV thread count {threads}: expected 0 or more")
    cv2.setNumThreads(threads)
    return int(cv2.getNumThreads())

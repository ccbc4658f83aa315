"""OpenCV's thread policy: the one place it is applied (the default is
:attr:`landing_target.model.detector.DetectorConfig.threads`, declared there once).

OpenCV runs parts of a detection (``ArucoDetector``'s thresholding windows and candidate
stages, ``remap``, ``resize``) on a worker pool of its own, process-wide. Building a detector
applies the configured size, so the daemon, replay, the simulator and the benchmark all run
under the same policy.

Why 2 on a 4-core Raspberry Pi 4: the daemon's own threads (the camera's decode, the pipeline,
the sender) need a core or two of their own, and a worker pool of two speeds up the frames
that are searched (the thresholding windows run in parallel) at the same total CPU time. On
the development machine (2 cores, shared, load about 15), ``landing-target bench --threads 1``
against ``--threads 2`` on the same rendered 1280x720 descent, run side by side: CPU time per
frame 7.59 against 7.48 ms, median detect+pose wall time 34.4 against 23.1 ms. Not measured on
a Pi: there, ``bench --threads N`` prints both figures for any N.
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

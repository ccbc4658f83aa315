"""OpenCV's thread policy: the one place it is applied (the default is
:attr:`landing_target.config.model.DetectorConfig.threads`, declared there once).

OpenCV runs parts of a detection (``ArucoDetector``'s thresholding windows and candidate
stages, ``remap``, ``resize``) on a worker pool of its own, process-wide. Building a detector
applies the configured size, so the daemon, replay, the simulator and the benchmark all run
under the same policy.

Why 1 (no worker threads), on a 4-core Raspberry Pi 4 too: the tracked paths work on small
windows, so OpenCV's pool has little to split, while every worker costs CPU. Measured with
``python benchmarks/bench_vision_cpu.py --passes 3 --threads 1,2`` on its two 1280x720
descents (shared 2-core machine, load 2.5-5; medians per frame, ms): ``total`` is the
process's CPU over all threads, ``caller`` the calling thread's alone, which is what stays on
a frame's critical path when the workers have cores of their own (as on the Pi), ``p90`` the
caller's 90th percentile (the frames searched in full)::

    bench descent (120 frames)       ours                   baseline
    threads                     total  caller  p90       total  caller
    1                           2.55   2.55    9.35      7.11   7.11
    2                           3.10   2.83    5.90      7.85   4.82
    flight720 (20 frames)
    1                           4.33   4.32    8.23      4.18   4.18
    2                           5.18   3.78    6.58      5.72   3.68

(An earlier run of the same benchmark, on a branch with more tracking checks and at load
15-17, measured 0, 1, 2 and 4 threads: 4 cost far more again, 0 the same as 1.)

A pool of two cost this pipeline a fifth more CPU per frame and shortened only the frames
searched in full (the p90); the median frame, a tracked one, gains little or nothing.
The baseline, a full-frame search every frame, is what a pool helps: its critical path
nearly halves. On the Pi the CPU a pool burns is wanted by the camera's decode, the sender and the field
page, and a Pi 4 throttles when hot, so the daemon runs OpenCV on its processing thread alone.
The wall times on the shared machine mostly measure the wait for a CPU (no better with a
pool); on a Pi, ``landing-target bench --threads N`` and the benchmark above print every
figure for any N.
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

"""OpenCV's thread policy: the one place it is applied (the default is
:attr:`landing_target.config.model.DetectorConfig.threads`, declared there once).

OpenCV runs parts of a detection (``ArucoDetector``'s thresholding windows and candidate
stages, ``remap``, ``resize``) on a worker pool of its own, process-wide. Building a detector
applies the configured size, so the daemon, replay, the simulator and the benchmark all run
under the same policy.

Why 1 (no worker threads), on a 4-core Raspberry Pi 4 too: the tracked paths work on small
windows, so OpenCV's pool has little to split, while every worker costs CPU. Measured with
``nice -n 10 python benchmarks/bench_vision_cpu.py --passes 3 --threads 0,1,2,4`` on its two
1280x720 descents (shared 2-core machine, load 15-17; medians per frame, ms): ``total`` is the
process's CPU over all threads, ``caller`` the calling thread's alone, which is what stays on
a frame's critical path when the workers have cores of their own (as on the Pi), ``p90`` the
caller's 90th percentile (the frames searched in full)::

    bench descent (120 frames)       ours                   baseline
    threads                     total  caller  p90       total  caller
    0                           5.75   5.73    11.2      7.62   7.62
    1                           5.44   5.44    10.4      6.97   6.97
    2                           7.98   5.15     8.4      8.35   4.78
    4                           9.41   5.17     8.7      9.90   4.25
    flight720 (20 frames)
    1                           8.47   8.47    12.1      3.77   3.77
    2                          13.34   8.84    13.9      5.69   3.26
    4                          24.11  10.19    15.1      8.32   2.98

A pool of two cost this pipeline 45-60 % more CPU (a fifth in an earlier run of the same
command) and shortened the critical path of the descent's full searches by a tenth to a fifth,
of its other frames and of flight720's not at all; four (oversubscribed here) cost far more.
The baseline, a full-frame search every frame, is what a pool helps: its critical path halves.
On the Pi the CPU a pool burns is wanted by the camera's decode, the sender and the field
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

"""OpenCV's thread policy: the one place it is applied (the default is
:attr:`landing_target.model.detector.DetectorConfig.threads`, declared there once).

OpenCV runs parts of a detection (``ArucoDetector``'s thresholding windows and candidate
stages, ``remap``, ``resize``) on a worker pool of its own, process-wide. Building a detector
applies the configured size, so the daemon, replay, the simulator and the benchmark all run
under the same policy.

Why 1 (no worker threads), on a 4-core Raspberry Pi 4 too: the tracked paths work on small
windows, so OpenCV's pool has little to split, while every worker costs CPU. Measured with
``benchmarks/bench_vision_cpu.py --passes 3 --threads 0,1,2,4`` on the two 1280x720 descents
(shared 2-core machine, load 14-15; medians per frame, ms): ``total`` is the process's CPU over
all threads, ``caller`` the calling thread's alone, which is what stays on a frame's critical
path when the workers have cores of their own (as on the Pi), ``p90`` the caller's 90th
percentile (the frames searched in full)::

    threads   ours total  caller  p90   baseline total  caller   (bench descent, 120 frames)
    0/1       5.5-6.4     5.5-6.4 11.1-11.6   7.8-8.4   7.8-8.4
    2         7.5         6.2     10.4        8.2       4.9
    4         10.4        6.3     9.6         10.9      4.1

A pool of two costs this pipeline about a fifth more CPU and shortens only the full searches'
critical path, by a tenth; four (oversubscribed here) costs 60 % more. The baseline, a
full-frame search every frame, is what a pool helps: its critical path halves. On the Pi the
CPU a pool would burn is wanted by the camera's decode, the sender and the field page, and a
Pi 4 throttles when hot, so the daemon runs OpenCV on its processing thread alone. The wall
times on the shared machine mostly measure the wait for a CPU (and were no better with a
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

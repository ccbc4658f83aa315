"""CPU priority of the daemon's helper threads (the frame encoder, the debug stream's and the
field page's HTTP servers): they yield the CPU to the pipeline when cores are short.

On Linux ``nice`` is per thread and a new thread inherits its creator's, so a server thread that
lowers itself lowers every request thread it starts. The helpers hold the GIL only briefly
(OpenCV's drawing and encoding run without it), so a preempted helper seldom keeps the pipeline
waiting on it; on a machine with a core to spare this changes nothing.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

# Ten steps of nice: a helper thread runnable beside the pipeline's gets about a tenth of its
# share of a contended core (the kernel's weights: 1024 at nice 0, 110 at nice 10).
HELPER_NICE_STEP = 10


def lower_this_thread(step: int = HELPER_NICE_STEP) -> None:
    """Raise the calling thread's nice value by ``step`` (at most 19). Never fails: a platform
    without per-thread priorities keeps the thread as it is."""
    if not hasattr(os, "setpriority"):
        return
    tid = threading.get_native_id()
    try:
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, now + step))
    except OSError as exc:  # lowering one's own priority is always allowed; report, never stop
        log.debug("thread %s keeps its priority: %s", threading.current_thread().name, exc)

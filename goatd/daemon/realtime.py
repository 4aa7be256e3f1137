"""Real-time scheduling of the control loop, where the system allows it.

The loop's thread asks for SCHED_FIFO itself, just before the first tick, rather than systemd applying
CPUSchedulingPolicy= to the whole process: threads started earlier (Zenoh's runtime, the IMU reader) keep normal
scheduling, and threads the loop starts afterwards (the motor bus worker) inherit FIFO, which is what the tick
waits on. Under systemd, ``LimitRTPRIO=`` in systemd/goatd.service is what lets an unprivileged daemon ask; a
refusal (no RLIMIT_RTPRIO, no CAP_SYS_NICE, RT group scheduling without a budget) leaves normal scheduling and is
reported, never fatal: a robot on a busy kernel is better than no robot.
"""

from __future__ import annotations

import errno
import logging
import os
import resource

log = logging.getLogger("goatd.daemon")


def enter_realtime(priority: int) -> str:
    """Put the calling thread under SCHED_FIFO at ``priority`` (0: leave it alone); what was done, in words, for
    the log and diag."""
    if priority <= 0:
        return "normal scheduling (daemon.realtime_priority 0)"
    if not hasattr(os, "sched_setscheduler"):
        return "normal scheduling (this platform has no sched_setscheduler)"
    try:
        # pid 0 is the calling thread on Linux: only this thread, and the ones it starts from now on.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        why = errno.errorcode.get(exc.errno or 0, str(exc.errno))
        limit = _rtprio_limit()
        text = f"normal scheduling (SCHED_FIFO {priority} refused: {why}; RLIMIT_RTPRIO {limit})"
        log.info("%s", text)
        return text
    return f"SCHED_FIFO priority {priority}"


def _rtprio_limit() -> str:
    try:
        soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (AttributeError, OSError):
        return "unknown"
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)

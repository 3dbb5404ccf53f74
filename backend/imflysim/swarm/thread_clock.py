"""How long the calling thread waited for a CPU: the run-queue wait that load adds to a step's wall time.

A step's wall-clock time is the sum of three parts: the CPU time its thread ran
(``time.thread_time``), the time it was ready to run but waited for a core that another
thread or process had (**run-queue wait**: a loaded machine), and the time it was off the
CPU by its own doing (**blocked**: it slept, waited on I/O, a lock, the GIL). The onboard
watchdog charges an algorithm its CPU time and its blocked time, never the run-queue wait:
a load spike — another process hogging the core — stretches the wall clock of a step
without the algorithm doing anything (``swarm/runner.py``).

Linux keeps the run-queue wait of every thread: the second field of
``/proc/thread-self/schedstat`` (``run_delay``, nanoseconds, the scheduler's
``sched_info``; ``Documentation/scheduler/sched-stats.rst``). Its first field, the CPU time,
is not used: for a running thread it lags by up to a scheduler tick, while
``time.thread_time`` is exact. Each thread keeps the file open (one ``pread`` a reading,
≈ 3 µs here, the cost of ``time.thread_time``); a forked child opens its own. Where the file
cannot be read (not Linux, a kernel without ``CONFIG_SCHED_INFO``), :func:`run_queue_wait_s`
is always 0 and :data:`AVAILABLE` is false: the watchdog then charges all time off the CPU, as
a plain wall clock would.
"""

from __future__ import annotations

import os
import threading

SCHEDSTAT_PATH = "/proc/thread-self/schedstat"


class _SchedstatFile:
    """One thread's open schedstat file; closed when the thread's locals go (the thread ended)."""

    def __init__(self, fd: int):
        self.fd = fd
        self.pid = os.getpid()

    def __del__(self) -> None:
        try:
            os.close(self.fd)  # in a forked child: the child's copy of the descriptor
        except OSError:
            pass


class _ThreadSchedstat(threading.local):
    """The calling thread's schedstat file, opened at its first reading (one per thread and process)."""

    def __init__(self) -> None:
        self.file: _SchedstatFile | None = None
        self.unavailable = False

    def read_ns(self) -> int | None:
        """``run_delay`` in nanoseconds, or ``None`` where it cannot be read."""
        if self.unavailable:
            return None
        if self.file is None or self.file.pid != os.getpid():  # the first reading, or a forked child
            fd = _open()
            if fd is None:
                self.unavailable = True
                return None
            self.file = _SchedstatFile(fd)
        try:
            return int(os.pread(self.file.fd, 96, 0).split()[1])
        except (OSError, IndexError, ValueError):
            return None


def _open() -> int | None:
    try:
        return os.open(SCHEDSTAT_PATH, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None


_schedstat = _ThreadSchedstat()


def run_queue_wait_s() -> float:
    """The calling thread's total run-queue wait since it started, in seconds (0.0 where unknown)."""
    ns = _schedstat.read_ns()
    return 0.0 if ns is None else ns * 1e-9


def _available() -> bool:
    fd = _open()
    if fd is None:
        return False
    try:
        fields = os.pread(fd, 96, 0).split()
        return len(fields) >= 3 and int(fields[2]) > 0  # a kernel without sched_info reads "0 0 0"
    except (OSError, ValueError):
        return False
    finally:
        os.close(fd)


AVAILABLE = _available()
"""Whether this machine reports run-queue waits (else the watchdog charges every off-CPU second)."""

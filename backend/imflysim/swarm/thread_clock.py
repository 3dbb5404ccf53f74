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
≈ 3 µs here, the cost of ``time.thread_time``; parsed only when needed); a forked child opens its own. Where the file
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

    def read(self) -> bytes:
        """The thread's schedstat line, or ``b""`` where it cannot be read."""
        f = self.file
        if f is None:
            if self.unavailable:
                return b""
            fd = _open()
            if fd is None:
                self.unavailable = True
                return b""
            f = self.file = _SchedstatFile(fd)
        try:
            return os.pread(f.fd, 96, 0)
        except OSError:
            return b""


def _open() -> int | None:
    try:
        return os.open(SCHEDSTAT_PATH, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None


_schedstat = _ThreadSchedstat()


def _forget_in_child() -> None:
    _schedstat.file = None  # the forking thread's file is the parent's thread: the child opens its own


os.register_at_fork(after_in_child=_forget_in_child)


def _run_delay_s(line: bytes) -> float:
    try:
        return int(line.split()[1]) * 1e-9
    except (IndexError, ValueError):
        return 0.0


def run_queue_stamp() -> bytes:
    """The calling thread's scheduler statistics now, unparsed (cheap: one ``pread``), for
    :func:`run_queue_wait_since_s` on the same thread."""
    return _schedstat.read()


def run_queue_wait_since_s(stamp: bytes) -> float:
    """How long the calling thread waited for a CPU since :func:`run_queue_stamp` gave ``stamp`` (0.0 where unknown)."""
    return _run_delay_s(_schedstat.read()) - _run_delay_s(stamp) if stamp else 0.0


def run_queue_wait_s() -> float:
    """The calling thread's total run-queue wait since it started, in seconds (0.0 where unknown)."""
    return _run_delay_s(_schedstat.read())


def _available() -> bool:
    line = _schedstat.read()
    fields = line.split()
    return len(fields) >= 3 and fields[2] != b"0"  # a kernel without sched_info reads "0 0 0"


AVAILABLE = _available()
"""Whether this machine reports run-queue waits (else the watchdog charges every off-CPU second)."""

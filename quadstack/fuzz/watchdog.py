"""A time and memory guard around one call in the main thread: a call that runs longer than its limit (CPU
time of the thread, so that a busy machine that preempts the call does not make it a hang), or
grows the process's resident memory by more than its limit, is interrupted with `Hang` (a BaseException,
so the vehicle's `except Exception` around a handler cannot swallow it). Pure Python loops are interrupted
between bytecodes; a long compiled call only when it returns."""

import os
import signal
import time

PAGE = os.sysconf("SC_PAGE_SIZE")
CHECK_S = 0.02  # how often the guard looks, s


class Hang(BaseException):
    """The guarded call ran too long or grew memory too much."""


def resident_bytes() -> int:
    """The process's resident memory now (bytes), from /proc/self/statm."""
    with open("/proc/self/statm", "rb") as f:
        return int(f.read().split()[1]) * PAGE


class Watchdog:
    """`with Watchdog(seconds, extra_bytes):` raises Hang inside the block when it runs past `seconds` of
    the thread's CPU time or the resident memory exceeds what it was on entry by `extra_bytes`."""

    def __init__(self, seconds: float, extra_bytes: int):
        self.seconds = seconds
        self.extra_bytes = extra_bytes

    def _check(self, signum, frame) -> None:
        grown = resident_bytes() - self._base
        if time.thread_time() > self._deadline or grown > self.extra_bytes:
            signal.setitimer(signal.ITIMER_REAL, 0)  # off before raising: Hang may surface in __exit__ itself
            if grown > self.extra_bytes:
                raise Hang(f"resident memory grew by {grown / 2**20:.0f} MiB")
            raise Hang(f"still running after {self.seconds:.2f} s of CPU")

    def __enter__(self):
        self._base = resident_bytes()
        self._deadline = time.thread_time() + self.seconds
        self._previous = signal.signal(signal.SIGALRM, self._check)
        signal.setitimer(signal.ITIMER_REAL, CHECK_S, CHECK_S)
        return self

    def __exit__(self, *exc) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self._previous)

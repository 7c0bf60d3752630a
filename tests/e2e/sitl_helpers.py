"""Helpers for multi-process tests: free loopback ports, subprocesses whose output is read with a deadline, a
`quadstack sitl` subprocess handle, and waits on conditions.

Every wait here ends on its condition (a line printed, a message seen, the vehicle's own time reached) and has a
wall-clock deadline only as a bound for a failure: generous, because a loaded machine may run a process at a
tenth of its quiet speed. No test should wait a fixed time for something to have happened."""

import os
import signal
import socket
import subprocess
import threading
import time

#: Wall seconds a process may take to print that it is ready: the sitl compiles its numba kernels first, which
#: with a cold cache takes tens of seconds on a quiet machine and took 460 s at load average 10 on 2 cores.
STARTUP_S = 900.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ProcessOutput:
    """A subprocess's text stdout, read line by line by a thread: waiting for a line has a deadline (a bare
    readline() blocks for as long as the process prints nothing), and the pipe never fills up."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._closed = True
            self._changed.notify_all()

    def wait_for(self, text: str, timeout: float) -> str:
        """The first line (since the start) that contains `text`. AssertionError if the process closed its output
        without printing it, TimeoutError after `timeout` wall seconds; both carry the output so far."""
        end = time.monotonic() + timeout
        with self._changed:
            seen = 0
            while True:
                for line in self.lines[seen:]:
                    if text in line:
                        return line
                seen = len(self.lines)
                if self._closed:
                    raise AssertionError(f"the process ended its output without {text!r}:\n{self.text()}")
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no line with {text!r} within {timeout:g} s:\n{self.text()}")
                self._changed.wait(left)

    def text(self) -> str:
        return "".join(self.lines)

    def finish(self, timeout: float = 10.0) -> str:
        """The whole output, once the process has closed it (call after the process ended)."""
        self._reader.join(timeout)
        return self.text()


def start_process(cmd: list[str], ready: str, timeout: float = STARTUP_S, **popen_args):
    """Popen(cmd) with stdout and stderr to one text pipe, once it has printed a line containing `ready`;
    (process, ProcessOutput). A process that fails to get ready is killed (with its session, if it has one)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen_args)
    output = ProcessOutput(proc)
    try:
        output.wait_for(ready, timeout)
    except BaseException:
        if popen_args.get("start_new_session"):
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.kill()
        proc.wait(timeout=30)
        raise
    return proc, output


class SitlProcess:
    def __init__(self, proc: subprocess.Popen, base_port: int, data_dir, output: ProcessOutput | None = None):
        """`output`: the reader of proc's stdout, if one is reading it already."""
        self.proc, self.base_port, self.data_dir = proc, base_port, data_dir
        self.output = output or ProcessOutput(proc)

    def vehicle_port(self, system_id: int) -> int:
        return self.base_port + system_id

    def stop(self, timeout: float = 60.0) -> tuple[int, str]:
        """SIGTERM, as a service manager would; returns (exit code, stdout). Stopping saves the parameters and
        finishes the flight logs: `timeout` wall seconds, generous for a loaded machine."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=timeout)
        return self.proc.returncode, self.output.finish()


def stop_process(proc: subprocess.Popen, reader: threading.Thread | None = None) -> None:
    """SIGTERM, 10 s to exit, then SIGKILL; then the thread that read its output."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
    if reader is not None:
        reader.join(timeout=5)


def wait_until(predicate, timeout: float, interval: float = 0.05, what: str = "condition"):
    """predicate()'s first true value, polled every `interval` s; TimeoutError after `timeout` wall seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise TimeoutError(f"{what} not met within {timeout:g} s")


class MavSocket:
    """A MAVLink 2 client (pymavlink's common dialect) on its own 127.0.0.1 UDP socket, talking to one
    remote address. Unlike mavutil's connections it keeps each datagram's source address, and it can send
    a GCS HEARTBEAT once per `heartbeat_period` wall seconds from inside its receive loops."""

    def __init__(self, remote: tuple[str, int], source_system: int = 255, source_component: int = 190,
                 heartbeat_period: float | None = None):
        from pymavlink.dialects.v20 import common as mavlink

        self.M = mavlink
        self.remote = remote
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.address = self.sock.getsockname()
        self.mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.heartbeat_period = heartbeat_period
        self._last_heartbeat = -float("inf")
        self.sent = 0
        self.received: list[tuple[tuple[str, int], object]] = []  # (source address, message), if `keep`
        self.keep = False

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.remote)
        self.sent += 1

    def _heartbeat_if_due(self) -> None:
        if self.heartbeat_period is not None and time.monotonic() - self._last_heartbeat >= self.heartbeat_period:
            self._last_heartbeat = time.monotonic()
            self.send(self.mav.heartbeat_encode(self.M.MAV_TYPE_GCS, self.M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def poll(self, timeout: float):
        """Messages of the next datagram as [(source address, message)], [] when none came within timeout."""
        self._heartbeat_if_due()
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return []
        out = [(addr, m) for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        if self.keep:
            self.received += out
        return out

    def wait(self, predicate, timeout: float):
        """The first message for which predicate(message) is true, or None after `timeout` wall seconds."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            for _addr, msg in self.poll(min(left, 0.1)):
                if predicate(msg):
                    return msg
        return None

    def wait_type(self, kind: str, timeout: float, condition=lambda m: True):
        return self.wait(lambda m: m.get_type() == kind and condition(m), timeout)

    def close(self) -> None:
        self.sock.close()

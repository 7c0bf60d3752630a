"""What the benchmarks that run the system from outside share: free loopback ports, the project's commands as
subprocesses whose output is drained and awaited with a deadline, and headless Chromium."""

import queue
import shutil
import socket
import subprocess
import sys
import threading
import time

#: Chromium's flags for a headless page on a machine without a GPU or network.
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port free now (UDP by default; socket.SOCK_STREAM for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_base_port(vehicles: int) -> int:
    """A SITL --base-port whose vehicles' UDP ports (base + 1 ... base + vehicles) are all free now: free_port
    vouches only for the base itself, and a neighbour taken by another process stops the SITL."""
    while True:
        base = free_port()
        sockets = []
        try:
            for k in range(1, vehicles + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()


def quadstack_command(*arguments: str) -> list[str]:
    """The command line of `quadstack ARGUMENTS...` run by this interpreter."""
    return [sys.executable, "-m", "quadstack.cli", *arguments]


class Process:
    """A subprocess whose merged stdout/stderr is drained by a thread (a full pipe would stall it), awaited line by
    line with deadlines, and typed at through its stdin (MAVProxy's prompt)."""

    def __init__(self, name: str, cmd: list[str], **popen_args):
        self.name = name
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, **popen_args)
        self.lines: queue.Queue = queue.Queue()
        self.tail: list[str] = []
        self._drainer = threading.Thread(target=self._drain, daemon=True)
        self._drainer.start()

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self.tail = (self.tail + [line.rstrip()])[-40:]
            self.lines.put(line)

    def type(self, text: str) -> None:
        """Write one line to the process's stdin."""
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def wait_for_line(self, prefix: str, timeout: float) -> str:
        """The first line from now on that starts with `prefix`; RuntimeError, with the output's tail, if the
        process ends or `timeout` wall seconds pass first."""
        return self._wait(lambda line: line.startswith(prefix), f"a line starting {prefix!r}", timeout)

    def wait_for_text(self, text: str, timeout: float) -> str:
        """The first line from now on that holds `text`; RuntimeError as wait_for_line."""
        return self._wait(lambda line: text in line, f"a line holding {text!r}", timeout)

    def _wait(self, matches, what: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=min(left, 0.5))
            except queue.Empty:
                if self.proc.poll() is not None and self.lines.empty():
                    break
                continue
            if matches(line):
                return line.strip()
        raise RuntimeError(f"{self.name} printed no {what} in {timeout:g} s (exit {self.proc.poll()}):\n"
                           + "\n".join(self.tail))

    def check(self) -> None:
        """RuntimeError, with the output's tail, if the process has exited."""
        if self.proc.poll() is not None:
            raise RuntimeError(f"{self.name} exited ({self.proc.returncode}):\n" + "\n".join(self.tail))

    def stop(self) -> int:
        """SIGTERM, 20 s, then SIGKILL; the exit status."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._drainer.join(timeout=5)
        return self.proc.returncode


def quietly(close) -> None:
    """Call `close`, ignoring what it raises (a crashed browser must not hide the first error)."""
    try:
        close()
    except Exception:
        pass


def launch_chromium(playwright):
    """Headless Chromium (the system's) from a started Playwright."""
    return playwright.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium",
                                      args=BROWSER_ARGS)

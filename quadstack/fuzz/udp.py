"""Fuzz a running vehicle over UDP (a `quadstack sitl` vehicle, or any MAVLink autopilot), loopback only:
once its HEARTBEAT is heard, quadstack.fuzz.mavlink_inputs' datagrams at most `rate` per second, bounded in count and in wall time, with
the ground station's HEARTBEAT every second. It checks what can be seen from outside: the vehicle keeps
sending HEARTBEATs (no gap over SILENCE_S) and answers every intact COMMAND_LONG / COMMAND_INT addressed to
it with a COMMAND_ACK of that command (counted per command id, after ANSWER_WAIT_S at the end), and reports
the vehicle's own reject counters from its last SYS_STATUS (quadstack's layout: flightstack/mavlink/rejects.py).
"""

import ipaddress
import socket
import time
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.datagrams import parse_datagram
from quadstack.addresses import send_address
from quadstack.fuzz.mavlink_inputs import GCS_COMPONENT, GCS_SYSTEM, MavlinkInputs, addressed_commands
from quadstack.fuzz.violations import Findings, Violation

SILENCE_S = 3.0  # s without a HEARTBEAT from the vehicle that count as it having stopped
ANSWER_WAIT_S = 2.0  # s given to the last commands' answers
CONNECT_TIMEOUT_S = 15.0  # s to wait for the vehicle's first HEARTBEAT


@dataclass
class UdpReport:
    sent: Counter = field(default_factory=Counter)  # kind -> datagrams
    commands: Counter = field(default_factory=Counter)  # command id -> intact commands addressed to the vehicle
    acks: Counter = field(default_factory=Counter)  # command id -> COMMAND_ACKs heard
    heartbeats: int = 0
    vehicle_rejects: dict = field(default_factory=dict)  # from its last SYS_STATUS
    findings: Findings = field(default_factory=Findings)


def loopback_address(text: str) -> tuple[str, int]:
    """(host, port) of HOST:PORT (or udp:HOST:PORT, quadstack/addresses.py) with HOST a loopback IPv4 address;
    ValueError for anything else."""
    host, port = send_address(text)
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{host}: the fuzzer sends to loopback addresses only")
    return host, port


class UdpFuzzer:
    def __init__(self, target: tuple[str, int], seed: int, system_id: int = 1, rate: float = 1000.0):
        self.target, self.seed, self.system_id, self.rate = target, seed, system_id, rate
        self.inputs = MavlinkInputs(seed, system_id)
        self.gcs = M.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.report = UdpReport()
        self._last_heartbeat = time.monotonic()
        self._silent_reported = False

    def _receive(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue
            for m in parse_datagram(self.parser, data):
                if m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.system_id:
                    continue
                kind = m.get_type()
                if kind == "HEARTBEAT":
                    self.report.heartbeats += 1
                    self._last_heartbeat = time.monotonic()
                    self._silent_reported = False
                elif kind == "COMMAND_ACK":  # to whichever source id the command claimed
                    self.report.acks[m.command] += 1
                elif kind == "SYS_STATUS":
                    self.report.vehicle_rejects = {
                        "drop_rate_comm_cpct": m.drop_rate_comm, "corrupt": m.errors_comm, "refused": m.errors_count1,
                        "handler_errors": m.errors_count2, "not_for_us": m.errors_count3}

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.target)
        except (BlockingIOError, ConnectionRefusedError):
            pass

    def connect(self, timeout_s: float | None = None) -> None:
        """The ground station's HEARTBEAT each second until the vehicle's first HEARTBEAT; RuntimeError if
        none comes within timeout_s (default CONNECT_TIMEOUT_S): nothing to fuzz there."""
        timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
        end = time.monotonic() + timeout_s
        while self.report.heartbeats == 0:
            if time.monotonic() > end:
                raise RuntimeError(f"no HEARTBEAT from system {self.system_id} at {self.target[0]}:{self.target[1]} "
                                   f"within {timeout_s:.0f} s")
            self._send(self.gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 M.MAV_STATE_ACTIVE).pack(self.gcs))
            for _ in range(100):
                self._receive()
                if self.report.heartbeats:
                    break
                time.sleep(0.01)

    def run(self, datagrams: int, seconds: float, progress=None) -> UdpReport:
        """Once connected, send up to `datagrams` for at most `seconds`, then wait ANSWER_WAIT_S for the last
        answers."""
        self.connect()
        start = time.monotonic()
        next_heartbeat = start
        sent = 0
        while sent < datagrams and time.monotonic() - start < seconds:
            now = time.monotonic()
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                self._send(self.gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                     M.MAV_STATE_ACTIVE).pack(self.gcs))
            d = next(self.inputs)
            self.report.sent[d.kind] += 1
            self.report.commands.update(addressed_commands(d.data, self.system_id))
            self._send(d.data)
            sent += 1
            self._receive()
            if now - self._last_heartbeat > SILENCE_S and not self._silent_reported:
                self._silent_reported = True
                self.report.findings.add(Violation("vehicle_silent", self.seed, d.index, d.kind, d.data.hex(),
                                                   f"no HEARTBEAT for {now - self._last_heartbeat:.1f} s"))
            if progress is not None and sent % 1000 == 0:
                progress(sent)
            time.sleep(max(0.0, start + sent / self.rate - time.monotonic()))
        end = time.monotonic() + ANSWER_WAIT_S
        while time.monotonic() < end:
            self._receive()
            time.sleep(0.01)
        for command, count in sorted(self.report.commands.items()):
            if self.report.acks[command] < count:
                self.report.findings.add(Violation("command_unanswered", self.seed, -1, "", "",
                                                   f"command {command}: {count} sent, "
                                                   f"{self.report.acks[command]} COMMAND_ACKs"))
        self.sock.close()
        return self.report

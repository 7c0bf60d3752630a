"""The vehicle under fuzz, in process and without sockets: a whole simulated vehicle (world, flight stack,
commander, MAVLink endpoint) hovering 1 m up in the room's centre, fed hostile datagrams between its control
steps, with its invariants checked as it goes.

Per datagram: receiving it ends within `hang_s` without growing memory by `memory_bytes` (else it is
interrupted, quadstack.fuzz.watchdog), no handler raised (VehicleEndpoint.handler_errors), every COMMAND_LONG /
COMMAND_INT it holds that is addressed to the vehicle (system id or 0, component 1 or 0) is answered by a
COMMAND_ACK of that command, and the vehicle's own output parses. Per control step (100 Hz of simulated time,
every `datagrams_per_step` datagrams): the step raises nothing and ends within `hang_s`, the true state and the estimate are
finite, the vehicle is inside the room (6 x 6 x 4 m, origin at the floor's centre, z up), its queues are
bounded (outbox, mission, flight plan, log requests, parser buffer), and it is flying unless it was told to
stop (an accepted command left it in LAND, RTL or MISSION, or disarmed) or a failsafe said why (a CRITICAL
STATUSTEXT).

A vehicle back on the ground is flown up again over MAVLink (NAV_TAKEOFF), as a ground station would; one
that left the room, went non-finite, hung or cannot take off is replaced by a new one, hovering.
"""

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack.commander import Commander, LandedState, Mode
from flightstack.mavlink.datagrams import parse_datagram
from flightstack.mavlink.endpoint import VehicleEndpoint
from flightstack.mavlink.log_protocol import MAX_QUEUED
from frames import room
from quadstack.fuzz.mavlink_inputs import GCS_COMPONENT, GCS_SYSTEM, Datagram, MavlinkInputs, addressed_commands
from quadstack.fuzz.violations import Findings, Violation, describe, message_signature
from quadstack.fuzz.watchdog import Hang, Watchdog
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle
from sim import dynamics
from sim.vehicle_model import QuadrotorParams
from sim.world import World

ROOM = room.BOUNDS_M  # m, K_E: (low, high) of x, y, z
ROOM_TOLERANCE = 0.05  # m: floor contact may sink the CoG a little
ADDRESS = ("127.0.0.1", 9)  # where the fuzzer's datagrams come from
SYSTEM_ID = 1
MAX_OUTBOX = 2000  # frames one control step or one datagram may leave in the outbox
MAX_PLAN = 10_000  # navigator items of the commander's flight plan
MAX_MISSION = 1000  # stored mission items (the fuzzer uploads at most 8)
STEPS_PER_S = 1_000_000_000 // CONTROL_PERIOD_NS
TAKEOFF_TIMEOUT_S = 20.0
#: After REPEAT_HANGS hangs of datagrams whose first message has one signature, such datagrams get
#: REPEAT_HANG_S (s, still 1000 times a handler's normal time): a known hang costs the run little.
REPEAT_HANGS, REPEAT_HANG_S = 3, 0.05
_ENDPOINT_LOG = "flightstack.mavlink.endpoint"


def _message_in_hand(exc: BaseException):
    """The message the endpoint was handling when `exc` was raised (VehicleEndpoint._handle's msg)."""
    tb, msg = exc.__traceback__, None
    while tb is not None:
        if tb.tb_frame.f_code.co_name == "_handle" and "msg" in tb.tb_frame.f_locals:
            msg = tb.tb_frame.f_locals["msg"]
        tb = tb.tb_next
    return msg


def _where(exc: BaseException) -> str:
    """The function an exception was raised in."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return "?" if tb is None else tb.tb_frame.f_code.co_name


def _signature_of(msg) -> str:
    kind = msg.get_type()
    return f"{kind} {msg.command}" if kind in ("COMMAND_LONG", "COMMAND_INT") else kind


class _LastError(logging.Handler):
    """Keeps the last handler failure the endpoint logged (message and exception)."""

    def __init__(self):
        super().__init__(logging.ERROR)
        self.text = self.signature = ""

    def emit(self, record: logging.LogRecord) -> None:
        exc = record.exc_info[1] if record.exc_info else None
        if exc is None:
            self.text = self.signature = record.getMessage()
            return
        msg = _message_in_hand(exc)
        self.text = f"{record.getMessage()}: {type(exc).__name__}: {exc}"
        self.signature = f"{'?' if msg is None else _signature_of(msg)}: {type(exc).__name__}"


class FuzzedVehicle:
    """One simulated vehicle with its endpoint, stepped as quadstack.sitl.SitlVehicle steps it (no log)."""

    def __init__(self, seed: int):
        p = dynamics.as_params(QuadrotorParams())
        world = World(np.random.SeedSequence([seed, SYSTEM_ID]), initial_state=dynamics.initial_state(p, (0.0, 0.0, None)))
        self.sim = LockstepVehicle(world=world)
        self.commander = Commander(self.sim.stack)
        self.endpoint = VehicleEndpoint(SYSTEM_ID, self.commander)

    def step(self) -> None:
        v, c = self.sim, self.commander
        v.step(use_external=v.stack.params["POS_SOURCE"] == 1, external_pose=self.endpoint.external_pose)
        if v.last_pose_ns is not None:
            c.pose_received(v.last_pose_ns)
        c.update(v.time_ns)
        self.endpoint.tick(v.time_ns)

    @property
    def position(self) -> np.ndarray:
        return self.sim.world.state[0:3]


@dataclass
class VehicleReport:
    sent: Counter = field(default_factory=Counter)  # kind -> datagrams
    rejected: Counter = field(default_factory=Counter)  # reason -> messages (RejectCounters, all vehicles)
    handler_errors: int = 0
    take_offs: int = 0  # flown up again over MAVLink after a commanded or failsafe landing
    replacements: int = 0  # new vehicles after a fatal violation
    signing_resets: int = 0  # SETUP_SIGNING with a key obeyed (it comes from this machine), turned off again
    simulated_s: float = 0.0
    slowest_step_ms: float = 0.0  # of the steps and inputs that did not hang
    slowest_input_ms: float = 0.0
    findings: Findings = field(default_factory=Findings)


class VehicleHarness:
    def __init__(self, seed: int, datagrams_per_step: int = 5, hang_s: float = 1.0, memory_bytes: int = 1 << 30):
        self.seed = seed
        self.inputs = MavlinkInputs(seed, SYSTEM_ID)
        self.datagrams_per_step = datagrams_per_step
        self.hang_s, self.memory_bytes = hang_s, memory_bytes
        self.gcs = M.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.report = VehicleReport()
        self._error = _LastError()
        self._last: Datagram = Datagram(-1, "none", b"")
        self._recent: list[str] = []  # what the last datagrams for the vehicle said, for state violations
        self._launches = 0
        self._hangs: Counter = Counter()  # first message signature -> hangs
        self.vehicle = self._hovering_vehicle()

    # ----- the vehicle's life -----
    def _hovering_vehicle(self) -> FuzzedVehicle:
        """A new vehicle, 2 s on the floor (its estimator converges), then NAV_TAKEOFF to MIS_TAKEOFF_ALT and
        1 s of hover."""
        self._launches += 1
        self.vehicle = FuzzedVehicle(self.seed * 1000 + self._launches)
        for _ in range(2 * STEPS_PER_S):
            self._quiet_step()
        if not self._take_off():
            raise RuntimeError("a new vehicle does not take off: the harness cannot fuzz it")
        for _ in range(STEPS_PER_S):
            self._quiet_step()
        self._stopped_ok = False
        self._stop_reported = False
        return self.vehicle

    def _take_off(self) -> bool:
        """NAV_TAKEOFF (NaN: MIS_TAKEOFF_ALT) until accepted, then the climb until HOLD in the air."""
        ep = self.vehicle.endpoint
        nan = math.nan
        ep.receive(self.gcs.command_long_encode(SYSTEM_ID, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan,
                                                nan).pack(self.gcs), ADDRESS)
        accepted = any(m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_NAV_TAKEOFF
                       and m.result == M.MAV_RESULT_ACCEPTED for m in self._drain())
        if not accepted:
            return False
        c = self.vehicle.commander
        for _ in range(int(TAKEOFF_TIMEOUT_S * STEPS_PER_S)):
            try:
                with Watchdog(self.hang_s, self.memory_bytes):
                    self._quiet_step()
            except Hang as hang:
                self._violation("hang", f"control step while taking off: {hang}", "control step")
                return False
            except Exception as err:
                self._violation("step_raised", f"while taking off, {_where(err)}: {type(err).__name__}: {err}",
                                f"{_where(err)}: {type(err).__name__}")
                return False
            if c.mode is Mode.HOLD and c.landed_state is LandedState.IN_AIR:
                return True
        return False

    def _heartbeat(self) -> None:
        """The ground station's HEARTBEAT, at each whole simulated second."""
        v = self.vehicle
        if v.sim.time_ns % 1_000_000_000 < CONTROL_PERIOD_NS:
            v.endpoint.receive(self.gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                         M.MAV_STATE_ACTIVE).pack(self.gcs), ADDRESS)

    def _quiet_step(self) -> None:
        """One control step with the ground station's heartbeat and no fuzz."""
        self._heartbeat()
        self.vehicle.step()
        self._drain()

    def _replace(self) -> None:
        self._retire()
        self.report.replacements += 1
        self.vehicle = self._hovering_vehicle()

    def _retire(self) -> None:
        """Add the vehicle's counters and time to the report."""
        ep = self.vehicle.endpoint
        r = ep.rejects
        self.report.rejected.update(corrupt=r.corrupt, not_for_us=r.not_for_us, refused=r.refused,
                                    handler_errors=r.handler_errors)
        self.report.handler_errors += ep.handler_errors
        self.report.simulated_s += self.vehicle.sim.time_ns / 1e9

    # ----- findings -----
    def _violation(self, invariant: str, detail: str, signature: str | None = None) -> None:
        """A violation by the last datagram; signature defaults to its message (type and command)."""
        d = self._last
        signature = message_signature(d.data) if signature is None else signature
        self.report.findings.add(Violation(invariant, self.seed, d.index, d.kind, d.data.hex(), detail, signature))

    def _recent_signature(self) -> str:
        """A state violation's: no one datagram explains it (the detail lists the last ones)."""
        return "recent inputs"

    def _drain(self) -> list:
        """Parse and empty the vehicle's outbox; its own frames must all parse."""
        ep = self.vehicle.endpoint
        if len(ep.outbox) > MAX_OUTBOX:
            self._violation("unbounded_outbox", f"{len(ep.outbox)} frames in the outbox", "outbox")
        out = []
        for _address, frame in ep.outbox:
            messages = parse_datagram(self.parser, frame)
            if any(m.get_type() == "BAD_DATA" for m in messages):
                self._violation("bad_output", f"the vehicle sent an unparseable frame {frame.hex()}", frame[7:10].hex())
            out += messages
        ep.outbox.clear()
        for m in out:
            if m.get_type() == "STATUSTEXT" and m.severity <= M.MAV_SEVERITY_CRITICAL:
                self._stopped_ok = True  # a failsafe, which says why
        return out

    # ----- fuzz -----
    def _feed(self, d: Datagram) -> None:
        v = self.vehicle
        ep, c = v.endpoint, v.commander
        errors = ep.handler_errors
        self._last = d
        start = time.perf_counter()
        hung = False
        first = message_signature(d.data)
        limit = self.hang_s if self._hangs[first] < REPEAT_HANGS else min(self.hang_s, REPEAT_HANG_S)
        try:
            with Watchdog(limit, self.memory_bytes):
                ep.receive(d.data, ADDRESS)
            self.report.slowest_input_ms = max(self.report.slowest_input_ms, (time.perf_counter() - start) * 1e3)
        except Hang as hang:
            hung = True  # the datagram's later messages were never handled: the hang is the finding
            self._hangs[first] += 1
            culprit = _message_in_hand(hang)
            self._violation("hang", f"receive: {hang} | handling: {str(culprit)[:300]} | input: {describe(d.data)}",
                            None if culprit is None else _signature_of(culprit))
        replies = self._drain()
        if ep.signing.on:  # a SETUP_SIGNING from this machine is obeyed by design; it would refuse all that follows
            ep.signing.signer.key = None
            self.report.signing_resets += 1
        said = describe(d.data, 160)
        if said != "no valid frame":
            self._recent = (self._recent + [f"#{d.index} {said}"])[-6:]
        if ep.handler_errors > errors:
            self._violation("handler_raised", f"{self._error.text} | input: {describe(d.data)}", self._error.signature)
        acked = {m.command for m in replies if m.get_type() == "COMMAND_ACK"}
        for command in [] if hung else addressed_commands(d.data, SYSTEM_ID):
            if command not in acked:
                self._violation("command_unanswered", f"command {command} | input: {describe(d.data)}",
                                f"command {command}")
        if acked and (c.mode in (Mode.LAND, Mode.RTL, Mode.MISSION) or not c.armed):
            self._stopped_ok = True  # told to land, return, fly a mission (which may land) or disarm

    def _step(self) -> bool:
        """One control step and the state invariants; False when the vehicle must be replaced."""
        v = self.vehicle
        self._heartbeat()
        recent = " || ".join(self._recent)
        start = time.perf_counter()
        try:
            with Watchdog(self.hang_s, self.memory_bytes):
                v.step()
        except Hang as hang:
            self._violation("hang", f"control step: {hang} | recent: {recent}", "control step")
            return False
        except Exception as err:  # the loop itself raised: the SITL process would have died here
            self._violation("step_raised", f"{_where(err)}: {type(err).__name__}: {err} | recent: {recent}",
                            f"{_where(err)}: {type(err).__name__}")
            return False
        self.report.slowest_step_ms = max(self.report.slowest_step_ms, (time.perf_counter() - start) * 1e3)
        self._drain()
        est = v.sim.stack.estimate
        if not np.isfinite(v.sim.world.state).all() or (est is not None and not (
                np.isfinite(est.position).all() and np.isfinite(est.attitude).all())):
            self._violation("state_not_finite", f"recent: {recent}", self._recent_signature())
            return False
        p = v.position
        if any(not low - ROOM_TOLERANCE <= x <= high + ROOM_TOLERANCE for x, (low, high) in zip(p, ROOM)):
            self._violation("left_room", f"at {np.round(p, 2).tolist()} m | recent: {recent}", self._recent_signature())
            return False
        ep, c = v.endpoint, v.commander
        sizes = {"mission": (len(ep.missions.items), MAX_MISSION), "plan": (len(c.mission), MAX_PLAN),
                 "log_requests": (ep.logs.queued, MAX_QUEUED), "parser_buffer": (ep.mav.buf_len(), 280)}
        for what, (size, bound) in sizes.items():
            if size > bound:
                self._violation("unbounded_memory", f"{what}: {size} > {bound} | recent: {recent}", what)
                return False
        on_ground = not c.armed or c.landed_state is LandedState.ON_GROUND
        if on_ground or c.landed_state is LandedState.LANDING:
            if not self._stopped_ok and not self._stop_reported:
                self._stop_reported = True
                self._violation("stopped_flying", f"{c.landed_state.name}, mode {c.mode.value} without a command or "
                                                  f"failsafe | recent: {recent}", self._recent_signature())
            if on_ground:
                self.report.take_offs += 1
                if not self._take_off():
                    return False
                self._stopped_ok = self._stop_reported = False
        return True

    def run(self, datagrams: int, progress=None) -> VehicleReport:
        """Feed `datagrams` datagrams, datagrams_per_step between control steps; progress(done) now and then."""
        logger = logging.getLogger(_ENDPOINT_LOG)
        logger.addHandler(self._error)
        logger.propagate = False  # a traceback per handler failure would flood the run; _LastError keeps it
        try:
            for done in range(datagrams):
                d = next(self.inputs)
                self.report.sent[d.kind] += 1
                self._feed(d)
                if (done + 1) % self.datagrams_per_step == 0 and not self._step():
                    self._replace()
                if progress is not None and (done + 1) % 1000 == 0:
                    progress(done + 1)
            self._retire()
        finally:
            logger.removeHandler(self._error)
            logger.propagate = True
        return self.report

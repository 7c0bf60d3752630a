"""The fuzzer (quadstack/fuzz/): its inputs are seeded and cover what the vehicle and the positioning service
take; its harnesses catch a handler that raises, a command left unanswered, a handler that hangs and a
service that raises (faults injected here); `quadstack fuzz` prints its JSON line; and the suite's bounded
runs, 20,000 datagrams each, seeded, find nothing."""

import itertools
import json

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.commands import CommandHandler
from flightstack.mavlink.endpoint import VehicleEndpoint
from positioning.service import PositioningService
from quadstack.cli import main
from quadstack.fuzz.mavlink_inputs import COMMANDS, KINDS, MavlinkInputs, handled_messages
from quadstack.fuzz.positioning_harness import PositioningHarness
from quadstack.fuzz.readings_inputs import KINDS as READINGS_KINDS
from quadstack.fuzz.readings_inputs import ReadingsInputs
from quadstack.fuzz.vehicle_harness import FuzzedVehicle, VehicleHarness

SUITE_DATAGRAMS = 20_000
SUITE_HANG_S = 0.5  # s; the slowest normal input or step measured 63 ms on this busy 2-core machine


def test_mavlink_inputs_are_seeded_and_cover_every_kind_message_and_command():
    """Seed 1 twice gives the same 5000 datagrams, seed 2 others; every kind appears; the valid frames hold
    every message type the vehicle handles and every command of its command handler; the vehicle's own
    system id, broadcast (0) and others appear as targets."""
    first = [d.data for d in itertools.islice(MavlinkInputs(1), 5000)]
    assert first == [d.data for d in itertools.islice(MavlinkInputs(1), 5000)]
    assert first != [d.data for d in itertools.islice(MavlinkInputs(2), 5000)]
    datagrams = list(itertools.islice(MavlinkInputs(1), 5000))
    assert {d.kind for d in datagrams} == set(KINDS)
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    messages = [m for d in datagrams if d.kind == "extreme" for m in parser.parse_buffer(d.data) or []]
    assert set(handled_messages()) <= {m.get_type() for m in messages}
    assert set(COMMANDS) <= {m.command for m in messages if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")}
    assert {0, 1, 255} <= {m.target_system for m in messages if hasattr(m, "target_system")}


def test_readings_inputs_are_seeded_and_cover_every_kind():
    """Seed 1 twice gives the same 3000 datagrams; every kind appears; each instant holds the four units'
    good frames."""
    first = list(itertools.islice(ReadingsInputs(1).instants(), 3000))
    assert [d.data for d in first] == [d.data for d in itertools.islice(ReadingsInputs(1).instants(), 3000)]
    assert {d.kind for d in first} == set(READINGS_KINDS) | {"good"}
    good = [d for d in first if d.kind == "good"]
    assert all(sum(1 for d in good if d.instant == n) == 4 for n in range(first[-1].instant))


def test_the_vehicle_harness_catches_a_raising_handler_an_unanswered_command_and_a_hang(monkeypatch):
    """1200 datagrams, seed 1, twice: as the vehicle is, then with TIMESYNC's handler raising, GET_HOME_POSITION
    left unanswered and PING's handler looping forever. Only the second run reports handler_raised for
    TIMESYNC, command_unanswered for command 410 and a hang in PING, each with its reproducer."""
    def findings(report, invariant: str, signature: str) -> list:
        return [v for v in report.findings.first if v.invariant == invariant and v.signature == signature]

    clean = VehicleHarness(1, hang_s=SUITE_HANG_S).run(1200)
    original = CommandHandler.command

    def drop_home(self, msg, p, frame):
        if msg.command != M.MAV_CMD_GET_HOME_POSITION:
            original(self, msg, p, frame)

    def raise_timesync(self, msg):
        raise RuntimeError("injected")

    def spin(self, msg):  # a busy loop: the watchdog counts the thread's CPU time (a sleeping loop took 80 s here)
        while True:
            pass

    monkeypatch.setattr(CommandHandler, "command", drop_home)
    monkeypatch.setattr(VehicleEndpoint, "_on_timesync", raise_timesync)
    monkeypatch.setattr(VehicleEndpoint, "_on_ping", spin)
    faulty = VehicleHarness(1, hang_s=SUITE_HANG_S).run(1200)
    for invariant, signature in (("handler_raised", "TIMESYNC: RuntimeError"), ("command_unanswered", "command 410"),
                                 ("hang", "PING")):
        assert not findings(clean, invariant, signature)
        assert findings(faulty, invariant, signature), (invariant, faulty.findings.signatures)
    assert "TIMESYNC failed: RuntimeError: injected" in findings(faulty, "handler_raised", "TIMESYNC: RuntimeError")[
        0].detail
    hung = findings(faulty, "hang", "PING")[0]
    assert hung.seed == 1 and bytes.fromhex(hung.hex) == list(itertools.islice(MavlinkInputs(1), hung.index + 1))[
        -1].data


def test_the_vehicle_harness_catches_a_vehicle_leaving_the_room_and_replaces_it(monkeypatch):
    """400 datagrams, with the simulated vehicle pushed 10 cm east per control step once 100 datagrams have
    gone in (until it is replaced): left_room is reported (east of x = 3 m) and the harness goes on with a
    new hovering vehicle."""
    original = FuzzedVehicle.step
    harness = VehicleHarness(1, hang_s=SUITE_HANG_S)

    def drifting(self):
        original(self)
        if sum(harness.report.sent.values()) > 100 and harness.report.replacements == 0:
            self.sim.world.state[0] += 0.1

    monkeypatch.setattr(FuzzedVehicle, "step", drifting)
    report = harness.run(400)
    left = [v for v in report.findings.first if v.invariant == "left_room"]
    assert left and left[0].detail.startswith("at [3.") and report.replacements >= 1


def test_the_positioning_harness_catches_a_raising_service(monkeypatch):
    """600 datagrams with the service's on_frame raising for frame counter 7 of unit 2: frame_raised, with
    that frame as its reproducer, and the harness carries on with a new service."""
    original = PositioningService.on_frame

    def on_frame(self, frame, receive_ns):
        if frame.unit_id == 2 and frame.frame == 7:
            raise ValueError("injected")
        original(self, frame, receive_ns)

    monkeypatch.setattr(PositioningService, "on_frame", on_frame)
    report = PositioningHarness(1, hang_s=SUITE_HANG_S).run(600)
    raised = [v for v in report.findings.first if v.invariant == "frame_raised"]
    assert raised and "ValueError: injected" in raised[0].detail
    assert report.replacements >= 1 and report.poses > 0


def test_quadstack_fuzz_prints_one_json_line_and_fails_on_violations(tmp_path, capsys):
    """`quadstack fuzz --target positioning --datagrams 400`: one JSON line on stdout (also in --json),
    datagrams per kind adding up to 400, rejected per reason, violations with reproducers; exit status 1
    exactly when there are violations."""
    out = tmp_path / "fuzz.json"
    status = main(["fuzz", "--target", "positioning", "--datagrams", "400", "--seed", "1", "--json", str(out)])
    line = capsys.readouterr().out.strip()
    result = json.loads(line)
    assert json.loads(out.read_text()) == result
    positioning = result["targets"]["positioning"]
    assert sum(positioning["sent"].values()) == 400 and positioning["rejected"]["malformed"] > 0
    assert result["violations"] == sum(positioning["violations"]["by_invariant"].values())
    assert result["violations"] == sum(positioning["violations"]["by_signature"].values())
    assert len(positioning["reproducers"]) == len(positioning["violations"]["by_signature"])
    assert status == (0 if result["ok"] else 1) and result["ok"] == (result["violations"] == 0)


def test_20000_hostile_datagrams_leave_a_hovering_vehicle_flying_and_answering():
    """20,000 datagrams of seed 1, 5 per control step (40 s of simulated time), into a vehicle
    hovering 1 m up: no handler raised, every command answered, no hang, the state finite and inside the
    room, the queues bounded, flying unless told to stop. The reject counters saw corrupt, refused and
    not-for-us input."""
    report = VehicleHarness(1, hang_s=SUITE_HANG_S).run(SUITE_DATAGRAMS)
    assert all(report.rejected[reason] > 0 for reason in ("corrupt", "refused", "not_for_us"))
    assert report.handler_errors == 0
    assert report.findings.counts == {}, [(v.invariant, v.index, v.detail[:200]) for v in report.findings.first]


def test_20000_hostile_datagrams_leave_the_positioning_service_posing():
    """20,000 datagrams of seed 1 (the units' good frames of two vehicles among 8 hostile ones per 20 ms
    instant): nothing raised, every pose finite, each vehicle posed at least every 5 instants. Corrupted
    readings were left out of poses (seed 1 #6528, a bit flip in u, was a whole vehicle's pose refused), and
    frames stamped ahead no longer take their instant from the units' own frames."""
    report = PositioningHarness(1, hang_s=SUITE_HANG_S).run(SUITE_DATAGRAMS)
    assert report.rejected["malformed"] > 0 and report.poses > 0 and report.rejected_readings > 0
    assert report.findings.counts == {}, [(v.invariant, v.index, v.detail[:200]) for v in report.findings.first]

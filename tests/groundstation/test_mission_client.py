"""The ground side of the mission protocol: against a scripted vehicle (order of messages, retries, refusals,
one transfer at a time), then against the real vehicle in process (tests/flightstack/vehicle_rig.py) and over
the ground link's UDP socket to a SITL vehicle."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mission import ItemKind
from frames.ned import GeoOrigin
from groundstation.link import GroundLink
from groundstation.mission_client import ITEM_TIMEOUT_S, MAX_RETRIES, TIMEOUT_S, MissionClient, MissionItemInt
from groundstation.mission_plan import items_to_plan, pentagon_plan, plan_to_items
from groundstation.vehicle_state import VehicleState
from quadstack.sitl import Sitl

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flightstack"))  # vehicle_rig lives there
from vehicle_rig import Rig

from quadstack.bench.harness import free_base_port

GCS, VEHICLE = (255, 190), (1, 1)
MISSION, FENCE = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE
ACCEPTED = M.MAV_MISSION_ACCEPTED


def describe(msg) -> tuple:
    """A message as (type, key field): the ACK's result, the count, or the seq; None for the others."""
    key = {"MISSION_ACK": "type", "MISSION_COUNT": "count", "MISSION_ITEM_INT": "seq",
           "MISSION_REQUEST_INT": "seq"}.get(msg.get_type())
    return msg.get_type(), getattr(msg, key) if key else None


def waypoints(n: int) -> list[MissionItemInt]:
    """n LOCAL_NED waypoints 1 m apart going north at 2 m, with deliberately wrong seq numbers."""
    return [MissionItemInt(99, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, param2=0.25, param4=float(k),
                           x=10_000 * k, y=-5_000, z=-2.0) for k in range(n)]


class ScriptedVehicle:
    """The client's counterpart written out by the test: what the client sends is parsed from its bytes into
    `sent`; `say` delivers one vehicle message (as bytes from system 1, component 1) to it."""

    def __init__(self):
        self.gcs = M.MAVLink(None, *GCS)
        self.vehicle = M.MAVLink(None, *VEHICLE)
        self._at_vehicle, self._at_gcs = M.MAVLink(None), M.MAVLink(None)
        self.sent: list = []
        self.results: list = []
        self.client = MissionClient(self.gcs, self._deliver, 1)

    def _deliver(self, msg) -> None:
        self.sent += self._at_vehicle.parse_buffer(msg.pack(self.gcs)) or []

    def say(self, msg, now_s: float = 0.0) -> bool:
        (received,) = self._at_gcs.parse_buffer(msg.pack(self.vehicle))
        return self.client.handle(received, now_s)

    def request(self, seq: int, now_s: float = 0.0, legacy: bool = False) -> bool:
        encode = self.vehicle.mission_request_encode if legacy else self.vehicle.mission_request_int_encode
        return self.say(encode(*GCS, seq, MISSION), now_s)

    def ack(self, result: int = ACCEPTED, now_s: float = 0.0) -> bool:
        return self.say(self.vehicle.mission_ack_encode(*GCS, result, MISSION), now_s)

    def count(self, n: int, now_s: float = 0.0) -> bool:
        return self.say(self.vehicle.mission_count_encode(*GCS, n, MISSION), now_s)

    def item(self, item: MissionItemInt, now_s: float = 0.0) -> bool:
        return self.say(item.to_message(self.vehicle, *GCS), now_s)

    def done(self, *result) -> None:
        self.results.append(result)

    def take(self) -> list[tuple]:
        """What the client sent since the last take, described."""
        out, self.sent = [describe(m) for m in self.sent], []
        return out


@pytest.fixture
def v():
    return ScriptedVehicle()


# ----- scripted vehicle -----

def test_upload_sends_count_answers_each_request_in_order_and_ends_on_the_ack(v):
    """COUNT 3 to (1, 1), mission type 0; each request (also a legacy MISSION_REQUEST) gets that MISSION_ITEM_INT,
    renumbered 0..2, the rest unchanged; progress follows the requested seq; ACCEPTED ends it."""
    items = waypoints(3)
    v.client.upload(items, 0.0, v.done)
    (count,) = v.sent
    assert describe(count) == ("MISSION_COUNT", 3)
    assert (count.target_system, count.target_component, count.mission_type) == (1, 1, MISSION)
    assert v.client.busy and v.client.status == "uploading 0/3" and v.client.progress == 0.0
    v.take()
    assert v.request(0, 0.1)
    assert v.request(1, 0.2, legacy=True)
    assert v.client.progress == pytest.approx(1 / 3)
    assert v.request(2, 0.3)
    assert v.client.status == "uploading 2/3"
    sent = v.sent
    assert [describe(m) for m in sent] == [("MISSION_ITEM_INT", 0), ("MISSION_ITEM_INT", 1), ("MISSION_ITEM_INT", 2)]
    for k, msg in enumerate(sent):
        assert MissionItemInt.from_message(msg) == MissionItemInt(**{**vars(items[k]), "seq": k})
        assert (msg.target_system, msg.target_component) == VEHICLE
    v.take()
    assert v.ack(ACCEPTED, 0.4)
    assert v.results == [(True, "uploaded 3 items")]
    assert not v.client.busy and v.client.progress == 1.0 and v.client.status == "uploaded 3 items"
    v.client.tick(10.0)
    assert v.take() == []


def test_a_lost_count_and_a_lost_item_are_re_sent_after_their_timeouts(v):
    """COUNT again after 1.5 s (the spec's default timeout), an item again after 0.25 s without the next request;
    a repeated request is answered again; progress then completes."""
    v.client.upload(waypoints(2), 0.0, v.done)
    v.client.tick(TIMEOUT_S - 0.01)
    assert v.take() == [("MISSION_COUNT", 2)]
    v.client.tick(TIMEOUT_S)
    assert v.take() == [("MISSION_COUNT", 2)]
    v.request(0, 1.6)
    v.client.tick(1.6 + ITEM_TIMEOUT_S - 0.01)
    assert v.take() == [("MISSION_ITEM_INT", 0)]
    v.client.tick(1.6 + ITEM_TIMEOUT_S)
    assert v.take() == [("MISSION_ITEM_INT", 0)]
    v.request(0, 1.9)  # the vehicle's own re-request crossed ours
    v.request(1, 2.0)
    assert v.take() == [("MISSION_ITEM_INT", 0), ("MISSION_ITEM_INT", 1)]
    v.ack(ACCEPTED, 2.1)
    assert v.results == [(True, "uploaded 2 items")]


def test_download_of_n_items_requests_each_in_turn_and_acknowledges_the_end(v):
    """REQUEST_LIST, COUNT 4, then REQUEST_INT 0..3 one after the other (a lost one re-sent after 0.25 s, a
    repeated COUNT and an item out of turn ignored), the final ACK ACCEPTED, done with the four items."""
    stored = [MissionItemInt(k, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, current=int(k == 2), param4=math.nan,
                             x=k, y=-k, z=-1.5) for k in range(4)]
    v.client.download(0.0, v.done)
    assert v.take() == [("MISSION_REQUEST_LIST", None)]
    assert v.client.status == "downloading"
    v.count(4, 0.1)
    assert v.take() == [("MISSION_REQUEST_INT", 0)]
    v.client.tick(0.1 + ITEM_TIMEOUT_S)  # request 0 was lost
    assert v.take() == [("MISSION_REQUEST_INT", 0)]
    v.count(4, 0.4)
    v.item(stored[1], 0.4)
    assert v.take() == []
    v.item(stored[0], 0.5)
    assert v.client.progress == 0.25 and v.client.status == "downloading 1/4"
    for k in (1, 2, 3):
        v.item(stored[k], 0.5 + 0.1 * k)
    assert v.take() == [("MISSION_REQUEST_INT", 1), ("MISSION_REQUEST_INT", 2), ("MISSION_REQUEST_INT", 3),
                        ("MISSION_ACK", ACCEPTED)]
    (ok, text, items), = v.results
    assert ok and text == "downloaded 4 items" and not v.client.busy and v.client.progress == 1.0
    assert [(i.seq, i.current, i.x, i.y, i.z) for i in items] == [(i.seq, i.current, i.x, i.y, i.z) for i in stored]
    assert all(math.isnan(i.param4) for i in items)


def test_an_empty_download_an_empty_upload_and_a_clear(v):
    """COUNT 0 finishes a download (with its ACK); an empty upload and CLEAR_ALL both end on the ACK."""
    v.client.download(0.0, v.done)
    v.count(0, 0.1)
    assert v.take() == [("MISSION_REQUEST_LIST", None), ("MISSION_ACK", ACCEPTED)]
    v.client.upload([], 0.2, v.done)
    v.ack(ACCEPTED, 0.3)
    v.client.clear(0.4, v.done)
    count, clear = v.sent
    assert describe(count) == ("MISSION_COUNT", 0)
    assert clear.get_type() == "MISSION_CLEAR_ALL" and clear.mission_type == MISSION
    v.ack(ACCEPTED, 0.5)
    assert v.results == [(True, "downloaded 0 items", []), (True, "mission cleared"), (True, "mission cleared")]
    assert v.client.status == "mission cleared"


def test_an_accepted_ack_that_cannot_be_the_answer_is_stale_and_ignored(v):
    """An ACCEPTED before the upload's last item went out, or during a download, ends nothing."""
    v.client.upload(waypoints(2), 0.0, v.done)
    v.ack(ACCEPTED, 0.05)
    v.request(0, 0.1)
    v.ack(ACCEPTED, 0.15)
    assert v.client.busy and v.results == []
    v.request(1, 0.2)
    v.ack(ACCEPTED, 0.3)
    v.client.download(0.4, v.done)
    v.ack(ACCEPTED, 0.45)
    v.count(1, 0.5)
    assert v.client.busy
    v.item(MissionItemInt(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_LAND), 0.6)
    assert [r[:2] for r in v.results] == [(True, "uploaded 2 items"), (True, "downloaded 1 item")]


def test_a_refusal_ends_the_transfer_with_the_result_name(v):
    """MAV_MISSION_UNSUPPORTED_FRAME during an upload, MAV_MISSION_INVALID_SEQUENCE during a download: done(False)
    with the name, nothing re-sent afterwards."""
    v.client.upload(waypoints(2), 0.0, v.done)
    v.request(0, 0.1)
    v.request(1, 0.2)
    v.ack(M.MAV_MISSION_UNSUPPORTED_FRAME, 0.3)
    v.client.download(0.4, v.done)
    v.count(2, 0.5)
    v.ack(M.MAV_MISSION_INVALID_SEQUENCE, 0.6)
    assert v.results == [(False, "upload failed: MAV_MISSION_UNSUPPORTED_FRAME"),
                         (False, "download failed: MAV_MISSION_INVALID_SEQUENCE", [])]
    assert not v.client.busy
    v.take()
    v.client.tick(30.0)
    assert v.take() == []


def test_five_retries_then_a_time_out_and_an_upload_or_download_is_cancelled(v):
    """An unanswered COUNT goes out 1 + 5 times, 1.5 s apart; then done(False, "timed out ...") and MISSION_ACK
    OPERATION_CANCELLED. A download stuck on an item likewise after 6 requests 0.25 s apart; a clear that is never
    answered just fails."""
    v.client.upload(waypoints(1), 0.0, v.done)
    for k in range(1, MAX_RETRIES + 2):
        v.client.tick(k * TIMEOUT_S)
    assert v.take() == [("MISSION_COUNT", 1)] * (MAX_RETRIES + 1) + [("MISSION_ACK", M.MAV_MISSION_OPERATION_CANCELLED)]
    assert v.results[-1][0] is False and v.results[-1][1].startswith("timed out")
    assert "MISSION_COUNT" in v.client.status
    v.client.download(10.0, v.done)
    v.count(3, 10.0)
    v.item(MissionItemInt(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT), 10.0)
    for k in range(1, MAX_RETRIES + 2):
        v.client.tick(10.0 + k * ITEM_TIMEOUT_S)
    assert v.take() == [("MISSION_REQUEST_LIST", None), ("MISSION_REQUEST_INT", 0)] + [
        ("MISSION_REQUEST_INT", 1)] * (MAX_RETRIES + 1) + [("MISSION_ACK", M.MAV_MISSION_OPERATION_CANCELLED)]
    assert v.results[-1][:2] == (False, v.client.status) and v.results[-1][2] == []
    v.client.clear(20.0, v.done)
    for k in range(1, MAX_RETRIES + 2):
        v.client.tick(20.0 + k * TIMEOUT_S)
    assert v.take() == [("MISSION_CLEAR_ALL", None)] * (MAX_RETRIES + 1)
    assert v.results[-1][0] is False and len(v.results) == 3


def test_one_transfer_at_a_time_others_are_refused_busy(v):
    """While an upload runs, a download, a clear and another upload are refused with "busy" and send nothing;
    the upload then completes."""
    v.client.upload(waypoints(1), 0.0, v.done)
    v.take()
    v.client.download(0.1, v.done)
    v.client.clear(0.1, v.done)
    v.client.upload(waypoints(2), 0.1)  # no callback: refused silently
    assert v.take() == [] and v.results == [(False, "busy", []), (False, "busy")]
    v.request(0, 0.2)
    v.ack(ACCEPTED, 0.3)
    assert v.take() == [("MISSION_ITEM_INT", 0)] and v.results[-1] == (True, "uploaded 1 item")


def test_only_mission_messages_addressed_to_us_are_taken(v):
    """A request for another ground station, a fence request and a HEARTBEAT are not ours (False, nothing sent);
    a stray mission message while idle is consumed and ignored."""
    v.client.upload(waypoints(2), 0.0, v.done)
    v.take()
    assert not v.say(v.vehicle.mission_request_int_encode(254, 190, 0, MISSION))
    assert not v.say(v.vehicle.mission_request_int_encode(*GCS, 0, FENCE))
    assert not v.say(v.vehicle.mission_ack_encode(255, 1, M.MAV_MISSION_DENIED, MISSION))
    assert not v.say(v.vehicle.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0))
    assert v.say(v.vehicle.mission_request_int_encode(0, 0, 0, MISSION))  # broadcast counts
    assert v.take() == [("MISSION_ITEM_INT", 0)] and v.client.busy
    v.request(1)
    v.ack()
    v.take()
    assert v.request(0) and v.take() == []


# ----- the real vehicle, in process -----

class RigGround:
    """A MissionClient and a VehicleState on the Rig's ground side, on simulated time: what the client sends goes
    into the vehicle at once, the vehicle's answers and telemetry come back after each control period. Each
    message in either direction is lost with probability `loss`."""

    def __init__(self, rig: Rig, loss: float = 0.0, seed: int = 0):
        self.rig, self.inbox, self.results = rig, [], []
        self.loss, self.rng = loss, np.random.default_rng(seed)
        self.state = VehicleState(1)
        self.client = MissionClient(rig.gcs, self._send, 1)

    def _kept(self, messages: list) -> list:
        return [m for m in messages if self.loss == 0.0 or self.rng.random() >= self.loss]

    def _send(self, msg) -> None:
        if self._kept([msg]):
            self.inbox += self._kept(self.rig.send(msg))

    def run(self, seconds: float = 0.0, until=lambda: False) -> None:
        end = self.rig.t + seconds
        while True:
            while self.inbox:
                msg = self.inbox.pop(0)
                self.state.apply(msg, self.rig.t)
                self.client.handle(msg, self.rig.t)
            if until() or self.rig.t >= end:
                return
            self.client.tick(self.rig.t)
            self.inbox += self._kept(self.rig.step())

    def transfer(self, start, *args) -> tuple:
        """Start a transfer (upload, download or clear, given its arguments before now_s), run until it is done;
        the arguments of its done callback."""
        n = len(self.results)
        start(*args, self.rig.t, lambda *result: self.results.append(result))
        self.run(10.0, until=lambda: len(self.results) > n)
        assert not self.client.busy
        return self.results[-1]


@pytest.fixture
def ground(tmp_path):
    rig = Rig(tmp_path)
    g = RigGround(rig)
    g.run(1.0)
    yield g
    rig.close()


def test_the_pentagon_uploads_to_the_vehicle_and_downloads_back(ground):
    """pentagon_plan uploaded: ACCEPTED, the commander's mission is take-off to 3 m above the floor (a height
    above home, which before arming is where the vehicle stands, as HOME_POSITION says), the six waypoints at the vertices, landing at vertex 1, tagged 0..7; downloaded back,
    the same plan within 1e-4 m."""
    plan = pentagon_plan()
    assert ground.transfer(ground.client.upload, plan_to_items(plan)) == (True, "uploaded 8 items")
    mission = ground.rig.commander.mission
    assert [it.kind for it in mission] == [ItemKind.TAKEOFF] + [ItemKind.WAYPOINT] * 6 + [ItemKind.LAND]
    assert [it.tag for it in mission] == list(range(8))
    standing_z = ground.rig.stack.estimate.position[2]
    assert ground.rig.commander.home is None and mission[0].position[2] + standing_z == pytest.approx(3.0, abs=1e-3)
    for item, wp in zip(mission[1:], plan[1:]):
        np.testing.assert_allclose(item.position, wp.position, atol=1e-4)
        assert math.isnan(item.yaw)
    ok, text, items = ground.transfer(ground.client.download)
    assert ok and text == "downloaded 8 items" and ground.client.progress == 1.0
    back = items_to_plan(items, ground.state.origin, 0.0)
    assert [w.kind for w in back] == [w.kind for w in plan]
    for a, b in zip(plan, back):
        np.testing.assert_allclose(b.position, a.position, atol=1e-4)
    assert [i.current for i in items] == [1] + [0] * 7  # the live flag: item 0 is current
    since = ground.rig.t + 1e-6  # after the transfer, which took no simulated time
    ground.run(4.0)  # the vehicle's download ended with our ACK: it sends no more of it
    assert not ground.rig.of("MISSION_COUNT", since) and not ground.rig.of("MISSION_ITEM_INT", since)


def test_global_items_decode_as_the_vehicle_decodes_them_and_clear_empties_its_mission(ground):
    """GPS_GLOBAL_ORIGIN arrives in the state as the vehicle's GeoOrigin; a mission in GLOBAL_INT and
    GLOBAL_RELATIVE_ALT_INT, uploaded and downloaded, decodes (items_to_plan through that origin) to the commander's
    positions within 1e-4 m; a refused item leaves the mission and reports its MAV_MISSION_RESULT; clear empties
    it."""
    origin = ground.state.origin
    assert origin == pytest.approx(GeoOrigin(), abs=1e-7)
    target = np.array([1.0, -1.5, 2.0])
    lat, lon, alt = origin.to_global(target)
    items = [MissionItemInt(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, param4=math.nan, z=2.0),
             MissionItemInt(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, param4=30.0,
                            x=round(lat * 1e7), y=round(lon * 1e7), z=alt),
             MissionItemInt(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_CHANGE_SPEED, param2=0.5),
             MissionItemInt(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, param4=math.nan)]
    assert ground.transfer(ground.client.upload, items) == (True, "uploaded 4 items")
    ok, _, downloaded = ground.transfer(ground.client.download)
    plan = items_to_plan(downloaded, origin, 0.0)  # 0.0: the vehicle's home height before arming
    mission = ground.rig.commander.mission
    assert [w.kind for w in plan] == ["takeoff", "waypoint", "land"] and len(mission) == 3
    assert plan[0].position[2] == pytest.approx(mission[0].position[2])
    np.testing.assert_allclose(plan[1].position, mission[1].position, atol=1e-4)
    np.testing.assert_allclose(plan[1].position, target, atol=0.02)
    assert plan[1].yaw_deg == pytest.approx(60.0) and mission[1].yaw == pytest.approx(math.radians(60.0))
    np.testing.assert_allclose(plan[2].position[:2], mission[2].position[:2], atol=1e-4)
    assert mission[2].tag == 3
    refused = [MissionItemInt(0, M.MAV_FRAME_BODY_FRD, M.MAV_CMD_NAV_WAYPOINT)]
    assert ground.transfer(ground.client.upload, refused) == (False, "upload failed: MAV_MISSION_UNSUPPORTED_FRAME")
    assert len(ground.rig.commander.mission) == 3
    assert ground.transfer(ground.client.clear) == (True, "mission cleared")
    ground.run(1.5)
    assert ground.rig.commander.mission == [] and ground.state.mission_total == 0


@pytest.mark.parametrize("seed", range(4))
def test_under_20_percent_loss_both_sides_retries_keep_the_transfers_exact(tmp_path, seed):
    """A fifth of all messages lost each way: the pentagon still uploads (the vehicle's mission exactly the plan)
    and downloads item for item, the ground's and the vehicle's retransmissions working together."""
    rig = Rig(tmp_path)
    try:
        ground = RigGround(rig, loss=0.2, seed=seed)
        ground.run(1.0)
        items = plan_to_items(pentagon_plan())
        assert ground.transfer(ground.client.upload, items) == (True, "uploaded 8 items")
        assert [it.tag for it in rig.commander.mission] == list(range(8))
        ok, _, back = ground.transfer(ground.client.download)
        assert ok
        assert [(i.command, i.x, i.y, i.z) for i in back] == [(i.command, i.x, i.y, i.z) for i in items]
    finally:
        rig.close()


# ----- through the ground link -----


def test_the_ground_link_holds_a_mission_client_per_vehicle(tmp_path):
    """Over UDP to a SITL vehicle: the link's state takes GPS_GLOBAL_ORIGIN, its mission client uploads the
    pentagon (ticked and fed by poll) and the vehicle's MISSION_CURRENT then counts 8 items."""
    link = GroundLink(("127.0.0.1", 0))
    sitl = Sitl(1, speed=0.0, gcs=[f"udp:127.0.0.1:{link.address[1]}"], base_port=free_base_port(1), data_dir=tmp_path)
    clock = {"t": 0.0}

    def run(seconds: float, until=lambda: False):
        for _ in range(int(seconds * 100)):
            sitl.step()
            clock["t"] += 0.01
            link.poll(clock["t"])
            if until():
                return

    try:
        run(0.5)
        v = link.vehicles[1]
        assert v.state.origin == pytest.approx(GeoOrigin(), abs=1e-7)
        results = []
        v.missions.upload(plan_to_items(pentagon_plan()), clock["t"], lambda ok, text: results.append(ok))
        run(3.0, until=lambda: results)
        assert results == [True]
        run(1.5)
        assert v.state.mission_total == 8 and len(sitl.vehicles[0].commander.mission) == 8
    finally:
        sitl.close()
        link.close()

"""The vehicle's MAVLink 2 endpoint: one system id, component 1 (the autopilot), common dialect.

It is pure of sockets: `receive(bytes, address)` takes datagrams, `tick(now_ns)` runs once per control
period on simulation time, and `outbox` collects the datagrams to send as (address, bytes). Every address
is a link of its own (flightstack/mavlink/links.py: its rates, budget and queues): an answer goes to the
link that asked, what is meant for all (HEARTBEAT, STATUSTEXT, parameter changes, mission progress) to every
link. The UDP socket lives in `flightstack.mavlink.udp`. Identity: a PX4-style quadrotor (see
flightstack/mavlink/modes.py and the README's MAVLink section for why), bytewise parameter encoding,
MISSION_INT, COMMAND_INT.

The endpoint parses, admits, routes and schedules; what a message means is its concern's module: commands
(`commands`), mission items (`mission_items`), offboard setpoints (`offboard`), external poses
(`external_pose`), telemetry (`telemetry.streams`), and the parameter, mission and log protocols.

All frame conversions between K_E (ENU, FLU bodies) and MAVLink's NED / FRD happen through frames.ned.
MAVLink's local frame (LOCAL_POSITION_NED, SET_POSITION_TARGET_LOCAL_NED, VISION_POSITION_ESTIMATE,
ATT_POS_MOCAP, MISSION_ITEM_INT in LOCAL_NED) shares K_E's origin: the room's floor centre.
"""

import logging
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from flightstack.commander import Commander, LandedState
from flightstack.mavlink import external_pose, ftp, offboard
from flightstack.mavlink.commands import CommandHandler
from flightstack.mavlink.datagrams import parse_datagram
from flightstack.mavlink.external_pose import ExternalPose
from flightstack.mavlink.links import Link, Links
from flightstack.mavlink.log_protocol import LogProtocol
from flightstack.mavlink.mission_items import MissionItems
from flightstack.mavlink.mission_protocol import MissionProtocol
from flightstack.mavlink.params_protocol import ParamProtocol
from flightstack.mavlink.rejects import RejectCounters
from flightstack.mavlink.signing import VehicleSigning
from flightstack.mavlink.telemetry.mission import mission_current
from flightstack.mavlink.telemetry.streams import BY_ID, DEFAULT_RATES_HZ, STREAM_GROUPS
from frames.constants import NS
from frames.ned import GeoOrigin

M = mavlink
log = logging.getLogger(__name__)


class VehicleEndpoint:
    """The MAVLink endpoint of one vehicle's commander and flight stack (system `system_id`, component 1)."""

    def __init__(self, system_id: int, commander: Commander, origin: GeoOrigin = GeoOrigin(),
                 on_param_change: Callable[[str, float], None] = lambda name, value: None):
        self.system_id = system_id
        self.commander = commander
        self.stack = commander.stack
        self.origin = origin
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.outbox: list[tuple[object, bytes]] = []  # (address, datagram)
        self.links = Links(system_id, M.MAV_COMP_ID_AUTOPILOT1,
                           {mid: int(NS / hz) for mid, hz in DEFAULT_RATES_HZ.items()},
                           pack=lambda msg, mav: self.signing.pack(msg, mav))  # signed when signing is on
        self._asker: tuple[Link, int, int] | None = None  # (link, system, component) of the message being handled
        self._replies: list | None = None  # the messages sent in answer to the message being handled
        self.external_pose: ExternalPose | None = None
        self.now_ns = 0
        self.received = 0
        self._statustext_id = 0  # last id of a chunked STATUSTEXT
        self.handler_errors = 0  # messages whose handling raised (logged)
        self.rejects = RejectCounters()
        self.signing = VehicleSigning(system_id, self.statustext)  # off until SETUP_SIGNING or a key file
        self.params = ParamProtocol(self.stack.params, self.mav, self.send, self.statustext,
                                    lambda: self.commander.landed_state is not LandedState.ON_GROUND, on_param_change,
                                    self._bulk_to_asker)
        self.mission_items = MissionItems(commander, origin, self.statustext)
        self.missions = MissionProtocol(self.mav, self.send, self.mission_items.stored, self.mission_items.set_current)
        self.missions.accepts = self.mission_items.result
        self.log_dir: Path | None = None  # whose *.mcap files LOG_REQUEST_LIST lists; set by the SITL's owner
        self.logs = LogProtocol(self.mav, self.send, lambda: self.log_dir,
                                lambda: "armed, a flight log is being written" if self.stack.armed else None,
                                self.statustext, self._bulk_to_asker)
        self.commands = CommandHandler(self)

    # ----- wire -----
    def add_link(self, address) -> Link:
        """A configured ground address (`--gcs`): a link from the start, telemetry flowing before it speaks."""
        return self.links.get(address, self.now_ns, configured=True)

    def send(self, msg, target_system: int | None = None, target_component: int | None = None) -> None:
        """Queue `msg` on its links. No target: the link that asked (while a message is handled), else all;
        target 0: all; a target: the link it was last heard on (the asker's own when it is the asker)."""
        if self._replies is not None:  # answering a message: the refusals among the replies are counted
            self._replies.append(msg)
        for link in self._destinations(target_system, target_component):
            link.queue(msg)

    def _destinations(self, target_system: int | None, target_component: int | None) -> list[Link]:
        asker = self._asker
        if target_system is None:
            return [asker[0]] if asker is not None else list(self.links)
        if target_system == 0:
            return list(self.links)
        if asker is not None and asker[1] == target_system and target_component in (0, asker[2]):
            return [asker[0]]
        link = self.links.route(target_system, target_component or 0)
        return [link] if link is not None else list(self.links)

    def asking_links(self) -> list[Link]:
        """The link of the message being handled; every link outside a message's handling."""
        return [self._asker[0]] if self._asker is not None else list(self.links)

    def _bulk_to_asker(self, key, source) -> None:
        """Start a paced transfer (source() gives its next message, None at the end) on the asking link."""
        for link in self.asking_links():
            link.add_bulk(key, source)

    def receive(self, data: bytes, address=None) -> None:
        """One datagram from `address`; every message in it is handled, and the answers go out at once."""
        link = self.links.get(address, self.now_ns) if address is not None else None
        for msg in parse_datagram(self.mav, data):
            self.received += 1
            if not self.rejects.admit(msg, self.system_id, M.MAV_COMP_ID_AUTOPILOT1):
                continue
            if not self.signing.admit(msg, address):
                continue
            if link is not None:
                self.links.heard(link, msg.get_srcSystem(), msg.get_srcComponent(), self.now_ns)
                self._asker = (link, msg.get_srcSystem(), msg.get_srcComponent())
            self._replies = []
            try:
                self._handle(msg)
            except Exception:  # one bad message must not take the autopilot (and every vehicle) down
                self.handler_errors += 1
                self.rejects.handler_errors += 1
                log.exception("vehicle %d: handling %s failed", self.system_id, msg.get_type())
            finally:
                self._asker = None
            self.rejects.judge_replies(self._replies)
            self._replies = None
        summary = self.rejects.summary(self.now_ns)
        if summary is not None:
            self.statustext(M.MAV_SEVERITY_NOTICE, summary)
        for each in self.links:
            self.outbox += [(each.address, datagram) for datagram in each.flush()]

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to every link, split into 50-character chunks with a shared id when longer (MAVLink 2)."""
        raw = text.encode("ascii", errors="replace")
        chunks = [raw[i:i + 50] for i in range(0, max(len(raw), 1), 50)]
        ident = 0
        if len(chunks) > 1:
            self._statustext_id = self._statustext_id % 65535 + 1
            ident = self._statustext_id
        for k, chunk in enumerate(chunks):
            self.send(self.mav.statustext_encode(severity, chunk, ident, k), 0, 0)

    # ----- per control period -----
    def tick(self, now_ns: int) -> None:
        self.now_ns = now_ns
        c = self.commander
        for notice in c.notices:
            self.statustext(notice.severity, notice.text)
        c.notices.clear()
        for seq in c.reached:
            if seq < len(self.missions.items):  # the mission may have been replaced or cleared meanwhile
                self.missions.item_reached(seq)
                self.missions.set_current(min(seq + 1, len(self.missions.items) - 1))
                self.send(mission_current(self))
        c.reached.clear()
        self.missions.tick(now_ns)
        busy = [link for link in self.links.by_address.values() if not link.idle(now_ns)]
        if not busy:  # most periods at the default rates: nothing due, nothing queued
            return
        built: dict = {}  # one message per stream and period, shared by the links it is due on

        def telemetry(mid: int):
            if mid not in built:
                built[mid] = BY_ID[mid].build(self)
            return built[mid]

        for link in busy:
            self.outbox += [(link.address, datagram) for datagram in link.tick(now_ns, telemetry)]

    # ----- incoming -----
    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if self.params.handle(msg) or self.missions.handle(msg, self.now_ns) or self.logs.handle(msg):
            return
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is not None:
            handler(msg)

    def _for_us(self, msg) -> bool:
        return msg.target_system in (0, self.system_id) and msg.target_component in (0, M.MAV_COMP_ID_AUTOPILOT1)

    def _on_heartbeat(self, msg) -> None:
        if msg.type == M.MAV_TYPE_GCS and self.signing.trusted(msg):
            self.commander.gcs_heartbeat(self.now_ns)

    def _on_ping(self, msg) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(self.now_ns, msg.ts1))

    def _on_file_transfer_protocol(self, msg) -> None:
        if msg.target_system not in (0, self.system_id):
            return
        reply = ftp.nak(bytes(msg.payload))
        self.send(self.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), reply))

    def _on_request_data_stream(self, msg) -> None:
        """The asking link's legacy stream groups (MAVProxy asks every 15 s): other links keep their rates."""
        if not self._for_us(msg) or self._asker is None:
            return
        groups = STREAM_GROUPS.values() if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [
            STREAM_GROUPS.get(msg.req_stream_id, ())]
        rate = msg.req_message_rate if msg.start_stop else 0
        for group in groups:
            for mid in group:
                self._asker[0].set_interval(mid, int(NS / rate) if rate > 0 else 0)

    def _on_command_long(self, msg) -> None:
        if self._for_us(msg):
            self.commands.command_long(msg)

    def _on_command_int(self, msg) -> None:
        if self._for_us(msg):
            self.commands.command_int(msg)

    def _on_set_position_target_local_ned(self, msg) -> None:
        if not self._for_us(msg):
            return
        if msg.coordinate_frame not in offboard.FRAMES:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"offboard: frame {msg.coordinate_frame} unsupported (LOCAL_NED only)")
            return
        setpoint = offboard.setpoint_from_mavlink(msg, self.stack.prefilter.state[0, :3])
        if isinstance(setpoint, str):
            self.commander.refusal_notice("offboard", f"offboard setpoint refused: {setpoint}")
            return
        self.commander.offboard_setpoint(setpoint.position, setpoint.velocity, setpoint.yaw)  # refusals: its notice

    def _on_vision_position_estimate(self, msg) -> None:
        self._external(external_pose.from_vision_position_estimate(msg, self.now_ns))

    def _on_att_pos_mocap(self, msg) -> None:
        self._external(external_pose.from_att_pos_mocap(msg, self.now_ns))

    def _external(self, pose: ExternalPose | str) -> None:
        """The pose for the estimator, or a refusal notice (at most one a second) with why."""
        if isinstance(pose, str):
            self.commander.refusal_notice("pose", f"external pose refused: {pose}")
            return
        self.external_pose = pose

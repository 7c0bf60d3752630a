"""Rejected MAVLink input (flightstack/mavlink/rejects.py, datagrams.py) on a whole vehicle's endpoint, in
process: counted by reason, in SYS_STATUS's error fields, summed up by a STATUSTEXT at most every 5 s, and a
truncated datagram that no longer costs the next one."""

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.rejects import SUMMARY_PERIOD_NS, is_refusal
from quadstack.fuzz.vehicle_harness import FuzzedVehicle

ADDRESS = ("127.0.0.1", 9)


def parse(outbox) -> list:
    """The messages of an endpoint's outbox of (address, datagram)."""
    parser = M.MAVLink(None)
    return [m for _address, datagram in outbox for m in parser.parse_buffer(datagram) or []]


class Gcs:
    def __init__(self):
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.vehicle = FuzzedVehicle(seed=1)
        self.endpoint = self.vehicle.endpoint

    def pack(self, msg) -> bytes:
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def command(self, command: int, target_system: int = 1, *params) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self.pack(self.mav.command_long_encode(target_system, 1, command, 0, *p))

    def send(self, data: bytes) -> list:
        self.endpoint.receive(data, ADDRESS)
        out = parse(self.endpoint.outbox)
        self.endpoint.outbox.clear()
        return out


def texts(messages) -> list[str]:
    """STATUSTEXTs, the chunks of a long one (same id) joined."""
    out, chunked = [], {}
    for m in messages:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(m.text)
        elif m.id in chunked:
            out[chunked[m.id]] += m.text
        else:
            chunked[m.id] = len(out)
            out.append(m.text)
    return out


def test_rejects_by_reason_in_sys_status_and_a_summary_at_most_every_5_s():
    """A bad CRC, a command for system 7, an unsupported command (MAV_RESULT_UNSUPPORTED), a PARAM_SET of no
    such parameter (PARAM_ERROR) and three bytes of garbage: corrupt 2, not for us 1, refused 2. SYS_STATUS
    (REQUEST_MESSAGE) then carries errors_comm 2, errors_count1 2, errors_count3 1, drop_rate_comm 2 of 6
    frames (3333 c%). The first corrupt frame gets a NOTICE summary at once, the next rejects within 5 s
    none, the first datagram after 5 s sums them up; a refusal alone (it has its own reason) calls for no
    summary."""
    g = Gcs()
    g.endpoint.tick(0)
    g.endpoint.outbox.clear()
    bad_crc = bytearray(g.command(M.MAV_CMD_GET_HOME_POSITION))
    bad_crc[-1] ^= 0xFF
    first = g.send(bytes(bad_crc))
    assert texts(first) == ["input rejected: 1 corrupt, 0 refused, 0 failed, 0 not for us"]
    assert {m.severity for m in first if m.get_type() == "STATUSTEXT"} == {M.MAV_SEVERITY_NOTICE}
    assert g.send(g.command(M.MAV_CMD_NAV_LAND, target_system=7)) == []
    unsupported = g.send(g.command(31999))
    assert [m.result for m in unsupported if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_UNSUPPORTED]
    refused = g.send(g.pack(g.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)))
    assert [m.get_type() for m in refused].count("PARAM_ERROR") == 1
    assert texts(g.send(b"\x00\x01\x02")) == []  # corrupt again, but the last summary is younger than 5 s
    assert not any(t.startswith("input rejected") for t in texts(unsupported + refused))
    r = g.endpoint.rejects
    assert (r.corrupt, r.not_for_us, r.refused, r.handler_errors) == (2, 1, 2, 0)

    g.endpoint.tick(SUMMARY_PERIOD_NS)
    g.endpoint.outbox.clear()
    reply = g.send(g.command(M.MAV_CMD_REQUEST_MESSAGE, 1, M.MAVLINK_MSG_ID_SYS_STATUS))
    assert texts(reply) == ["input rejected: 1 corrupt, 2 refused, 0 failed, 1 not for us"]
    status = [m for m in reply if m.get_type() == "SYS_STATUS"][-1]
    assert (status.errors_comm, status.errors_count1, status.errors_count2, status.errors_count3) == (2, 2, 0, 1)
    assert status.drop_rate_comm == 3333  # 2 corrupt frames of 6, this one included
    g.endpoint.tick(3 * SUMMARY_PERIOD_NS)
    assert texts(g.send(g.command(31999))) == ["command 31999 unsupported"]  # a refusal calls for no summary


def test_a_truncated_datagram_does_not_swallow_the_next_command():
    """A datagram holding the first 20 bytes of a PARAM_SET, then a whole NAV_LAND command: the command is
    answered (pymavlink's stream parser kept the 20 bytes and read the command's frame as the rest of the
    PARAM_SET's, bad CRC, before datagrams were parsed one by one); the truncated one counts as corrupt."""
    g = Gcs()
    g.endpoint.tick(0)
    g.endpoint.outbox.clear()
    partial = g.pack(g.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 1.0, M.MAV_PARAM_TYPE_REAL32))[:20]
    g.send(partial)
    reply = g.send(g.command(M.MAV_CMD_GET_HOME_POSITION))
    assert [m.command for m in reply if m.get_type() == "COMMAND_ACK"] == [M.MAV_CMD_GET_HOME_POSITION]
    assert g.endpoint.rejects.corrupt == 1
    assert g.endpoint.mav.buf_len() == 0


def test_refusals_are_read_from_the_replies():
    """COMMAND_ACK ACCEPTED and IN_PROGRESS are no refusals; DENIED, FAILED, UNSUPPORTED are; MISSION_ACK ACCEPTED is not, MISSION_ACK ERROR is; every
    PARAM_ERROR is; other messages are not."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)

    def ack(result: int):
        return mav.command_ack_encode(M.MAV_CMD_NAV_LAND, result, 0, 0, 255, 190)

    assert not is_refusal(ack(M.MAV_RESULT_ACCEPTED)) and not is_refusal(ack(M.MAV_RESULT_IN_PROGRESS))
    assert all(is_refusal(ack(r)) for r in (M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED, M.MAV_RESULT_UNSUPPORTED))
    assert not is_refusal(mav.mission_ack_encode(255, 190, M.MAV_MISSION_ACCEPTED, 0))
    assert is_refusal(mav.mission_ack_encode(255, 190, M.MAV_MISSION_ERROR, 0))
    assert is_refusal(mav.param_error_encode(255, 190, b"X", -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST))
    assert not is_refusal(mav.heartbeat_encode(2, 12, 0, 0, 3))

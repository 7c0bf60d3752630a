"""The command client alone, against a scripted vehicle: ACKs reach their callbacks, unanswered commands are
re-sent with a raised confirmation counter and time out, and commands of the same id queue."""

from pymavlink.dialects.v20 import common as M

from groundstation.command_client import MAX_RETRIES, RETRY_S, CommandClient


def make_client():
    sent = []
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    return CommandClient(mav, sent.append, 1), sent, M.MAVLink(None, srcSystem=1, srcComponent=1)


def ack(vehicle_mav, command: int, result: int = M.MAV_RESULT_ACCEPTED):
    return vehicle_mav.command_ack_encode(command, result, 0, 0, 255, 190)


def test_ack_result_and_retries_until_time_out():
    client, sent, vehicle = make_client()
    results = []
    client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], 0.0, lambda r, t: results.append((r, t)))
    assert len(sent) == 1 and sent[0].param1 == 1 and sent[0].confirmation == 0
    client.handle(ack(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_DENIED), 0.1)
    assert results == [(M.MAV_RESULT_DENIED, "denied")]

    client.command(M.MAV_CMD_NAV_LAND, [], 1.0, lambda r, t: results.append((r, t)))
    now = 1.0
    for _ in range(MAX_RETRIES + 1):
        now += RETRY_S + 0.01
        client.tick(now)
    assert [m.confirmation for m in sent[1:]] == list(range(MAX_RETRIES + 1))
    assert results[-1] == (None, "no answer") and not client.pending


def test_same_command_id_waits_for_the_first_answer():
    """Two SET_MESSAGE_INTERVALs: the second goes out only when the first is answered (an ACK names the
    command, not its parameters), then both callbacks fire in order."""
    client, sent, vehicle = make_client()
    order = []
    for message_id in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
        client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, [message_id, 20000], 0.0,
                       lambda r, t, m=message_id: order.append(m))
    client.command(M.MAV_CMD_NAV_LAND, [], 0.0)  # another id goes out at once
    assert [(m.command, m.param1) for m in sent] == [(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE),
                                                     (M.MAV_CMD_NAV_LAND, 0.0)]
    client.handle(ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL), 0.05)
    assert sent[-1].param1 == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED and sent[-1].confirmation == 0
    client.tick(0.3)  # not yet due for a retry: measured from its own start
    assert len(sent) == 3
    client.handle(ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL), 0.35)
    assert order == [M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED]
    assert not client.queued and list(client.pending) == [M.MAV_CMD_NAV_LAND]

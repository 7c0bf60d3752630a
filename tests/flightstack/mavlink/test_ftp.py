"""MAVLink FTP refused (flightstack/mavlink/ftp.py): the NAK of a request keeps its sequence number and
session and names the refused opcode."""

from flightstack.mavlink import ftp

OPEN_FILE_RO = 4  # MAVLink FTP opcode


def test_a_request_gets_a_nak_of_unknown_command_with_its_sequence_session_and_opcode():
    request = bytes([0x34, 0x12, 7, OPEN_FILE_RO]) + bytes(247)
    reply = ftp.nak(request)
    assert len(reply) == ftp.PAYLOAD_BYTES == 251
    assert reply[0:3] == request[0:3]  # seq (uint16 LE), session
    assert (reply[3], reply[4], reply[5]) == (ftp.FTP_NAK, 1, OPEN_FILE_RO)  # opcode, size, req_opcode
    assert reply[12] == ftp.FTP_ERR_UNKNOWN_COMMAND
    assert not any(reply[6:12]) and not any(reply[13:])

"""MAVLink FTP, refused: no file service here. Every request gets a NAK, so MAVProxy falls back to
PARAM_REQUEST_LIST at once."""

FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 9
PAYLOAD_BYTES = 251


def nak(request: bytes) -> bytearray:
    """The FILE_TRANSFER_PROTOCOL payload that refuses `request` (a payload): its sequence number and
    session, opcode NAK, one byte of data, the refused opcode and ERR_UNKNOWN_COMMAND."""
    reply = bytearray(PAYLOAD_BYTES)
    reply[0:3] = request[0:3]  # seq, session
    reply[3] = FTP_NAK
    reply[4] = 1  # size of data
    reply[5] = request[3]  # the refused opcode
    reply[12] = FTP_ERR_UNKNOWN_COMMAND
    return reply

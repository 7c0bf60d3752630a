"""One UDP datagram, one parse: the MAVLink frames a datagram holds, with nothing carried over to the next.

pymavlink's parser is a byte stream: the bytes of a truncated frame at the end of a datagram stay in its
buffer and, with the frame's declared length, swallow the start of the next datagrams (one truncated
datagram used to cost the next good command). Over UDP every datagram starts on a frame boundary (MAVLink's
UDP transport sends whole frames), so what is left unparsed at its end is dropped here.
"""

from pymavlink.dialects.v20 import common as mavlink


def parse_datagram(mav: mavlink.MAVLink, data: bytes) -> list:
    """The messages in `data` (MAVLink_bad_data for what could not be read, MAVLink_unknown for ids outside
    the dialect); a partial frame at its end is dropped, so the parser starts the next datagram empty."""
    try:
        messages = mav.parse_buffer(data) or []
    except Exception as err:  # robust_parsing reports bad frames as BAD_DATA; anything else is one bad datagram
        messages = [mavlink.MAVLink_bad_data(bytearray(data), f"unparseable: {err!r}")]
    if mav.buf_len():
        messages.append(mavlink.MAVLink_bad_data(mav.buf[mav.buf_index:], "truncated frame"))
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    return messages

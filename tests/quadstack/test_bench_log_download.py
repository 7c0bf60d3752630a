"""`quadstack bench mavlink-log`'s readings of MAVProxy: its "Finished downloading" line and the re-requests in
its telemetry log (a tlog: each frame after its 8-byte big-endian receive time in us), and the command line."""

import struct

from pymavlink.dialects.v20 import common as M

from quadstack.bench.log_download import TO_THE_END, parse_finished, rerequested
from quadstack.cli import build_parser


def test_finished_line():
    line = "Finished downloading flight.bin (3400000 bytes 12.3 seconds, 276.4 kbyte/sec 7 retries)\n"
    assert parse_finished(line) == (276.4, 7)


def test_rerequests_per_download(tmp_path):
    """Two downloads of a 9000-byte log: the first asked 900 bytes again in two requests (one past the end
    counts only up to it), the second nothing; other messages are no requests."""
    mav = M.MAVLink(None, 255, 190)
    messages = [mav.heartbeat_encode(6, 8, 0, 0, 4), mav.log_request_data_encode(1, 1, 1, 0, TO_THE_END),
                mav.log_request_data_encode(1, 1, 1, 900, 450), mav.log_request_data_encode(1, 1, 1, 8550, 4000),
                mav.log_request_end_encode(1, 1), mav.log_request_data_encode(1, 1, 1, 0, TO_THE_END)]
    tlog = tmp_path / "mav.tlog"
    tlog.write_bytes(b"".join(struct.pack(">Q", 1_700_000_000_000_000 + k) + m.pack(mav)
                              for k, m in enumerate(messages)))
    assert rerequested(tlog, 9000) == [(0.1, 2), (0.0, 0)]


def test_command_line():
    args = build_parser().parse_args(["bench", "mavlink-log", "--log-bytes", "1000", "--repeats", "2"])
    assert (args.target, args.log_bytes, args.repeats) == ("mavlink-log", 1000, 2)

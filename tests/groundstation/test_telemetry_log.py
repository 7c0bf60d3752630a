"""The ground station's telemetry log: a few seconds of two in-process SITL vehicles recorded through the ground
link, read back with the mcap reader (topics per system id, counts equal what was received, every message valid
against its schema and its raw frame re-parsing to the same fields); then flushing and odd messages alone."""

import base64
import importlib.metadata
import io
import math
import socket
import struct
import time

import jsonschema
import orjson
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from pymavlink.dialects.v20 import common as M
from pymavlink.generator.mavcrc import x25crc

from groundstation.link import GroundLink
from groundstation.telemetry_log import FLUSH_S, TelemetryRecorder, default_path
from quadstack.bench.harness import free_base_port
from quadstack.sitl import Sitl

UNKNOWN_ID = 42424  # a message id the common dialect does not have



def unknown_frame(system_id: int, component_id: int, seq: int) -> bytes:
    """A valid MAVLink 2 frame of message UNKNOWN_ID (CRC without a CRC_EXTRA, which nobody here knows)."""
    payload = b"\x01\x02\x03"
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, system_id, component_id, UNKNOWN_ID & 0xFFFF,
                         UNKNOWN_ID >> 16)
    return header + payload + struct.pack("<H", x25crc(header[1:] + payload).crc)


def as_json(value):
    """A pymavlink field value as the log's JSON holds it: NaN and infinities as null."""
    if isinstance(value, list):
        return [as_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def messages_on_disk(path) -> int:
    """The messages a reader gets from the file as it is now, unfinished or not."""
    n = 0
    try:
        for record in StreamReader(io.BytesIO(path.read_bytes())).records:
            n += isinstance(record, Message)
    except EndOfFile:  # the end of a file still being written
        pass
    return n


def read(path) -> tuple[dict, list]:
    """(metadata by name, [(topic, schema dict, row, message record)])."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        rows = [(channel.topic, orjson.loads(schema.data), orjson.loads(message.data), message)
                for schema, channel, message in reader.iter_messages()]
    return metadata, rows


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """3 s of two vehicles, plus 3 HEARTBEATs of vehicle 1's component 191 and 3 unknown messages of system 7."""
    tmp = tmp_path_factory.mktemp("telemetry")
    path = tmp / "telemetry" / "run.mcap"
    recorder = TelemetryRecorder(path, "udpin:127.0.0.1:0")
    link = GroundLink(("127.0.0.1", 0), recorder=recorder)
    sitl = Sitl(2, speed=0.0, gcs=[f"udp:127.0.0.1:{link.address[1]}"], base_port=free_base_port(2), data_dir=tmp)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    companion = M.MAVLink(None, 1, 191)
    start_ns, polled, t = time.time_ns(), 0, 0.0
    for step in range(300):
        sitl.step()
        t += 0.01
        if step % 100 == 50:
            other.sendto(companion.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4).pack(companion),
                         link.address)
            other.sendto(unknown_frame(7, 42, step // 100), link.address)
        polled += link.poll(t)
    while more := link.poll(t):  # what is still queued on loopback, until the socket is empty
        polled += more
    end_ns = time.time_ns()
    received = {sid: v.state.received for sid, v in link.vehicles.items()}
    recorder.close()
    sitl.close()
    link.close()
    other.close()
    metadata, rows = read(path)
    return dict(path=path, polled=polled, received=received, start_ns=start_ns, end_ns=end_ns, metadata=metadata,
                rows=rows, count=recorder.count)


def test_topics_per_system_and_counts(recorded):
    """A channel per (system id, message type); as many messages as the link parsed; per vehicle, its autopilot's
    messages are the ones the link took (VehicleState.received), and the extra component's are there too."""
    rows = recorded["rows"]
    assert len(rows) == recorded["polled"] == recorded["count"] > 900  # 3 s x 2 vehicles x 164 messages/s
    topics = {topic for topic, *_ in rows}
    assert {"/mavlink/1/HEARTBEAT", "/mavlink/2/HEARTBEAT", "/mavlink/1/ATTITUDE", "/mavlink/2/LOCAL_POSITION_NED",
            f"/mavlink/7/UNKNOWN_{UNKNOWN_ID}"} <= topics
    assert {topic.split("/")[2] for topic in topics} == {"1", "2", "7"}
    for sid in (1, 2):
        autopilot = [row for topic, _, row, _ in rows
                     if topic.startswith(f"/mavlink/{sid}/") and row["header"]["component_id"] == 1]
        assert len(autopilot) == recorded["received"][sid]
    companion = [row for topic, _, row, _ in rows if row["header"]["component_id"] == 191]
    assert len(companion) == 3 and all(row["type"] == M.MAV_TYPE_ONBOARD_CONTROLLER for row in companion)
    unknown = [row for topic, _, row, _ in rows if topic.endswith(f"UNKNOWN_{UNKNOWN_ID}")]
    assert [row["header"] for row in unknown] == [{"system_id": 7, "component_id": 42, "sequence": k} for k in range(3)]


def test_messages_are_valid_and_their_raw_frames_reparse(recorded):
    """Each message: valid against its channel's schema; its raw frame parses with pymavlink to the same type,
    header and fields; log_time = publish_time = its receive time, within the recording; the MCAP sequence is
    the MAVLink one."""
    validators = {}
    for topic, schema, row, message in recorded["rows"]:
        validator = validators.setdefault(schema["title"], jsonschema.Draft7Validator(schema))
        validator.validate(row)
        frame = base64.b64decode(row["raw"])
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        (parsed,) = parser.parse_buffer(frame)
        assert topic.endswith("/" + parsed.get_type()) and bytes(parsed.get_msgbuf()) == frame
        if parsed.get_msgId() != -2:  # a known message: the same header and every field
            assert row["header"] == {"system_id": parsed.get_srcSystem(), "component_id": parsed.get_srcComponent(),
                                     "sequence": parsed.get_seq()}
            assert {name: as_json(getattr(parsed, name)) for name in parsed.fieldnames} == \
                {name: row[name] for name in parsed.fieldnames}
        assert recorded["start_ns"] <= message.log_time == message.publish_time <= recorded["end_ns"]
        assert message.sequence == row["header"]["sequence"]
    assert {"mavlink.HEARTBEAT", "mavlink.ATTITUDE_QUATERNION", "mavlink.BATTERY_STATUS",
            "mavlink.COMMAND_ACK"} <= set(validators)


def test_metadata(recorded):
    meta = recorded["metadata"]["quadstack.telemetry"]
    assert meta["software_version"] == importlib.metadata.version("quadstack")
    assert meta["link_address"] == "udpin:127.0.0.1:0"
    assert recorded["start_ns"] - 10**9 <= int(meta["start_time_ns"]) <= recorded["start_ns"]
    assert meta["start_time_utc"].endswith("+00:00")


def test_schema_of_fields(tmp_path):
    """Arrays as arrays of their length, char[] as strings, floats nullable (NaN), integers as integers; text
    pymavlink cannot decode is kept readable; BAD_DATA is not recorded."""
    mav, parser = M.MAVLink(None, 3, 1), M.MAVLink(None)
    parser.robust_parsing = True
    messages = [mav.attitude_quaternion_encode(5, 1.0, 0.0, 0.0, 0.0, math.nan, 0.0, math.inf, [0.0, math.nan, 0, 0]),
                mav.statustext_encode(4, b"ok \xff\xfe", 0, 0), mav.log_data_encode(2, 180, 3, bytes(range(90)))]
    recorder = TelemetryRecorder(tmp_path / "t.mcap")
    for msg in messages:
        (parsed,) = parser.parse_buffer(msg.pack(mav))
        recorder.record(parsed, 1000)
    for bad in parser.parse_buffer(b"\xfd\x09garbage that is not a frame") or []:
        recorder.record(bad, 1000)
    recorder.close()
    _, rows = read(tmp_path / "t.mcap")
    assert [topic for topic, *_ in rows] == ["/mavlink/3/ATTITUDE_QUATERNION", "/mavlink/3/STATUSTEXT",
                                             "/mavlink/3/LOG_DATA"]
    (_, q_schema, q, _), (_, text_schema, text, _), (_, data_schema, data, _) = rows
    assert q["rollspeed"] is None and q["yawspeed"] is None and q["repr_offset_q"] == [0.0, None, 0.0, 0.0]
    assert q_schema["properties"]["repr_offset_q"]["maxItems"] == 4
    assert q_schema["properties"]["time_boot_ms"]["type"] == "integer"
    assert text_schema["properties"]["text"] == {"type": "string", "maxLength": 50, "description": "char[50]"}
    assert isinstance(text["text"], str) and text["text"].startswith("ok ")
    assert data["data"] == list(range(90)) and data_schema["properties"]["data"]["items"] == {"type": "integer"}
    assert data_schema["properties"]["count"]["description"] == "uint8_t, bytes"


def test_flushed_every_second(tmp_path):
    """Nothing waits in memory for more than FLUSH_S of the clock: a file cut off after a flush (a crash) still
    holds every message up to it."""
    now = [0.0]
    path = tmp_path / "t.mcap"
    recorder = TelemetryRecorder(path, clock=lambda: now[0])
    mav, parser = M.MAVLink(None, 1, 1), M.MAVLink(None)
    (heartbeat,) = parser.parse_buffer(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav))

    for k in range(50):
        now[0] = k * 0.1
        recorder.record(heartbeat, k)
        assert messages_on_disk(path) >= k + 1 - FLUSH_S / 0.1
    recorder.close()
    assert messages_on_disk(path) == 50


def test_default_path():
    path = default_path()
    assert path.parent.as_posix() == "var/telemetry" and path.suffix == ".mcap" and path.stem.endswith("Z")

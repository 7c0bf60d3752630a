"""The log tools (`quadstack log info | export | params | plot | recover`, `quadstack replay`) on damaged files:
a truncated file, flipped bits, a zeroed block (each still partly readable), an empty file, a text file and a
missing file. A readable part is used and one stderr line says what was skipped (exit status 1); a file with
nothing to read is one stderr line (exit status 2); never a traceback. `log recover` refuses an input with
nothing to salvage and writes no file."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flightstack.mission import ItemKind, MissionItem
from groundstation.replay import ReplayApp
from logs import topics
from logs.mcap_writer import McapWriter
from logs.reader import FlightLog, LogError
from quadstack.cli import main
from quadstack.flight_log import FlightLogger
from quadstack.lockstep import LockstepVehicle

ROOT = Path(__file__).resolve().parents[2]
READABLE = ("truncated", "flipped", "zeroed")
UNREADABLE = {"empty": "empty file", "text": "not an MCAP file", "missing": "No such file or directory"}


def _rechunk(src: Path, dst: Path) -> None:
    """src rewritten in 128 KiB chunks, its messages in log-time order: the flight log's writer also cuts a
    chunk every second of wall time and frames its rows in batches as large as the writer fell behind, so both
    the chunks and the order of topics within them depend on the machine's load."""
    writer = McapWriter(dst, chunk_size=1 << 17, flush_interval_s=math.inf)
    writer.start("x-quadstack")
    schemas, channels = {}, {}
    with open(src, "rb") as f:
        reader = make_reader(f)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], dict(channel.metadata))
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
    writer.finish()


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """A 12 s flight's log (in 128 KiB chunks) and its damaged copies, by kind."""
    folder = tmp_path_factory.mktemp("damaged")
    flown, whole = folder / "flown.mcap", folder / "whole.mcap"
    vehicle = LockstepVehicle(np.random.SeedSequence(3))
    logger = FlightLogger(flown, 3, 1, None, vehicle.stack.params, vehicle.time_ns)
    logger.status("HOLD", False, "ON_GROUND", None)
    items = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.2), 0.0), MissionItem.waypoint(0.5, 0.0, 1.2, 0.0, 1)]
    for k in range(1200):
        if k == 100:
            vehicle.stack.start_mission(items)
            logger.mission(items)
            logger.status("MISSION", True, "TAKEOFF", None)
        vehicle.step()
        logger.step(vehicle)
    logger.close()
    _rechunk(flown, whole)
    data = whole.read_bytes()
    with open(whole, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 10
    paths = {kind: folder / f"{kind}.mcap" for kind in (*READABLE, *UNREADABLE)}
    paths["truncated"].write_bytes(data[:len(data) * 6 // 10])
    flipped = bytearray(data)
    for chunk in (chunks[1], chunks[3]):  # a bit in the middle of two chunks' compressed records
        flipped[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x10
    paths["flipped"].write_bytes(bytes(flipped))
    zeroed = bytearray(data)
    zeroed[len(data) // 3:len(data) // 3 + 65536] = bytes(65536)
    paths["zeroed"].write_bytes(bytes(zeroed))
    paths["empty"].write_bytes(b"")
    paths["text"].write_text("time,x,y\n0.0,1.0,2.0\n")
    return {"whole": whole, **paths}


def _run(capsys, *argv) -> tuple[int, str, list[str]]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, [line for line in err.replace("\r", "\n").splitlines() if line.strip()]


@pytest.mark.parametrize("kind", [*READABLE, *UNREADABLE])
@pytest.mark.parametrize("tool", ["info", "export", "params", "plot"])
def test_each_tool_on_each_damage(logs, tmp_path, capsys, tool, kind):
    args = {"info": [], "export": ["--csv", str(tmp_path / "csv")], "params": [], "plot": ["--out", str(tmp_path)]}
    status, out, err = _run(capsys, "log", tool, str(logs[kind]), *args[tool])
    assert not any("Traceback" in line for line in err)
    if kind in UNREADABLE:
        assert status == 2 and out == "" and len(err) == 1
        assert err[0].startswith(f"quadstack log {tool}: {logs[kind]}: {UNREADABLE[kind]}")
        return
    assert status == 1, err
    assert err[-1].startswith(f"quadstack log {tool}: {logs[kind]}: damaged: ")
    assert ("no readable summary" if kind == "truncated" else "chunks skipped") in err[-1]
    if tool == "info":
        whole = FlightLog(logs["whole"]).counts
        got = json.loads(out)
        assert 0 < sum(t["messages"] for t in got["topics"].values()) < sum(whole.values())
        assert err[-1] == f"quadstack log info: {got['damage']}"
    elif tool == "plot":
        assert len(list(tmp_path.glob("*.png"))) == 9


def test_the_damage_is_what_was_skipped(logs):
    """The truncated file is read from what recovery salvages (the messages of its whole chunks); the flipped
    bits fail two chunks' CRC32 and the zeroed block at least one; the rest of each is read."""
    whole = FlightLog(logs["whole"])
    n = whole.counts[topics.ESTIMATE]
    cut = FlightLog(logs["truncated"])
    assert "no readable summary" in cut.damage and 0.3 * n < len(cut.messages(topics.ESTIMATE)[1]) < 0.7 * n
    flipped = FlightLog(logs["flipped"])
    assert flipped.damage is None  # its summary is whole: nothing is known to be skipped until read
    assert 0.6 * n < len(flipped.messages(topics.ESTIMATE)[1]) < n
    assert flipped.damage.endswith(f"2 of {len(whole.summary.chunk_indexes)} chunks skipped (not where the index "
                                   f"says, failing their CRC32 or not decoding)")
    zeroed = FlightLog(logs["zeroed"])
    assert 0.6 * n < len(zeroed.messages(topics.ESTIMATE)[1]) < n and "chunks skipped" in zeroed.damage
    for kind, reason in UNREADABLE.items():
        with pytest.raises(LogError, match=reason):
            FlightLog(logs[kind])


def test_replay_of_damaged_logs(logs, capsys):
    """A damaged log replays what it holds, its damage listed; an unreadable one is one line, exit status 2."""
    app = ReplayApp([logs["truncated"], logs["flipped"]], port=0)
    try:
        assert len(app.damage) == 2 and all(len(track.t) > 100 for track in app.tracks)
        assert app.url.startswith("http://127.0.0.1:") and not app.url.endswith(":0")  # the port viser took
    finally:
        app.close()
    for kind, reason in UNREADABLE.items():
        status, out, err = _run(capsys, "replay", str(logs[kind]), "--port", "0")
        assert status == 2 and len(err) == 1 and err[0].startswith(f"quadstack replay: {logs[kind]}: {reason}")


def test_recover_salvages_damaged_logs_and_refuses_empty_ones(logs, tmp_path, capsys):
    whole = sum(FlightLog(logs["whole"]).counts.values())
    for kind in READABLE:
        out = tmp_path / f"{kind}.recovered.mcap"
        status, report, err = _run(capsys, "log", "recover", str(logs[kind]), "--out", str(out))
        assert status == 0 and err == []
        assert 0 < json.loads(report)["messages"] < whole and FlightLog(out).damage is None
    for kind, reason in {**UNREADABLE, "empty": "nothing to salvage"}.items():
        out = tmp_path / f"{kind}.recovered.mcap"
        status, report, err = _run(capsys, "log", "recover", str(logs[kind]), "--out", str(out))
        assert status == 2 and report == "" and len(err) == 1 and reason in err[0]
        assert not out.exists() and not list(tmp_path.glob("*.partial"))


@pytest.mark.e2e
@pytest.mark.parametrize("argv, status, says", [
    (["log", "info", "{truncated}"], 1, "damaged: no readable summary"),
    (["log", "info", "{empty}"], 2, "empty file (0 bytes)"),
    (["log", "plot", "{missing}", "--out", "{tmp}"], 2, "No such file or directory"),
    (["log", "recover", "{empty}", "--out", "{tmp}/out.mcap"], 2, "nothing to salvage"),
    (["replay", "{text}", "--port", "0"], 2, "not an MCAP file"),
])
def test_the_real_command_line(logs, tmp_path, argv, status, says):
    argv = [a.format(tmp=tmp_path, **logs) for a in argv]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-m", "quadstack.cli", *argv], capture_output=True, text=True, env=env,
                         timeout=300)
    err = run.stderr.splitlines()
    assert run.returncode == status and len(err) == 1 and says in err[0] and "Traceback" not in run.stderr
    assert not (tmp_path / "out.mcap").exists()


def test_params_against_a_bad_file(logs, tmp_path, capsys):
    bad = tmp_path / "bad.params"
    bad.write_text("MPC_XY_P 1 2\n")
    for against, says in ((tmp_path / "nothing.params", "--against {}: No such file or directory"),
                          (bad, "--against {}: not a parameter file (line 1: expected 2"),
                          (logs["text"], "{}: not an MCAP file")):
        status, out, err = _run(capsys, "log", "params", str(logs["whole"]), "--against", str(against))
        assert status == 2 and out == "" and len(err) == 1, err
        assert err[0].startswith(f"quadstack log params: {says.format(against)}")

"""The on-board flight log (logs/flight_log.py) against its contract (logs/topics.py): a short take-off and
hover logged by FlightLogger, and SITL flights logged arm to disarm, read back with mcap's reader."""

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import defaultdict

import jsonschema
import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from flightstack.mission import ItemKind, MissionItem
from logs import flight_log, topics
from logs.flight_log import RING_ROWS
from logs.mcap_writer import MAGIC
from quadstack.flight_log import FlightLogger
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle
from quadstack.sitl import Sitl
from quadstack.step_record import STEP_RECORD, gathered_views

VALIDATORS = {topic: jsonschema.Draft7Validator(schema) for topic, schema in topics.SCHEMAS.items()}


def read(path) -> tuple[dict, dict[str, list[tuple[int, dict]]]]:
    """(metadata records by name, topic -> [(log_time ns, message)] in file order)."""
    messages = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.publish_time == message.log_time
            messages[channel.topic].append((message.log_time, orjson.loads(message.data)))
    return metadata, messages


@pytest.fixture(scope="module")
def hover_log(tmp_path_factory):
    """1 s on the floor, take-off to 1 m, hover; BS_POS_A1 changed at 3 s. Returns what the flight used."""
    path = tmp_path_factory.mktemp("log") / "hover.mcap"
    vehicle = LockstepVehicle(np.random.SeedSequence(3))
    registry = vehicle.stack.params
    log = FlightLogger(path, 3, 7, "params.json", registry, vehicle.time_ns)
    log.status("HOLD", False, "ON_GROUND", None)
    poses, powers = [], []
    for k in range(500):
        if k == 100:
            items = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0)]
            vehicle.stack.start_mission(items)
            log.mission(items)
            log.status("TAKEOFF", True, "TAKEOFF", None)
            log.status("TAKEOFF", True, "TAKEOFF", None)  # unchanged: not recorded
            log.log_line(2, "take-off")
        if k == 300:
            registry.set("BS_POS_A1", 0.8)
        vehicle.step()
        log.step(vehicle)
        if vehicle.stack.estimator.ready:
            if vehicle.pose is not None:
                poses.append((vehicle.pose.time_ns, vehicle.pose.position.copy()))
            if vehicle.power is not None:
                powers.append(vehicle.power.time_ns)
    last = {"truth": vehicle.world.state.copy(), "volts": vehicle.volts.copy(), "time_ns": vehicle.time_ns}
    log.close()
    return path, log.rows, poses, powers, last, registry


def test_every_per_step_topic_has_one_message_per_control_step(hover_log):
    path, rows, poses, powers, _, _ = hover_log
    _, messages = read(path)
    assert 490 <= rows <= 500  # the estimator starts at the first positioning sample
    for topic in topics.PER_STEP:
        assert len(messages[topic]) == rows, topic
    assert len(messages[topics.TF]) == 2 * rows
    assert len(messages[topics.POSITIONING]) == len(poses) >= rows // 2 - 1  # 50 Hz, each sample used once
    assert [t for t, _ in messages[topics.POSITIONING]] == [t for t, _ in poses]
    np.testing.assert_allclose([m["position"] for _, m in messages[topics.POSITIONING]], [p for _, p in poses],
                               rtol=1e-6, atol=1e-7)  # float32 text
    assert [t for t, _ in messages[topics.POWER]] == powers and len(powers) >= rows // 10 - 1


def test_every_message_validates_against_its_schema(hover_log):
    """Every message of every topic, the Foxglove ones against topics.py's Foxglove schemas."""
    _, messages = read(hover_log[0])
    assert set(messages) == set(topics.SCHEMAS)
    for topic, rows in messages.items():
        for _, message in rows:
            VALIDATORS[topic].validate(message)
    assert all(m["simulation_truth"] is True for _, m in messages[topics.TRUTH])
    children = [m["child_frame_id"] for _, m in messages[topics.TF]]
    assert children[0::2] == [topics.BODY_FRAME] * (len(children) // 2)
    assert children[1::2] == [topics.TRUTH_FRAME] * (len(children) // 2)


def test_log_times_step_by_the_control_period(hover_log):
    """Per-step topics: strictly increasing by exactly 10 ms (TF in pairs); stamps equal the log time."""
    path, _, _, _, last, _ = hover_log
    _, messages = read(path)
    for topic in topics.PER_STEP:
        times = np.array([t for t, _ in messages[topic]])
        assert np.all(np.diff(times) == CONTROL_PERIOD_NS), topic
        assert times[-1] == last["time_ns"]
    tf = np.array([t for t, _ in messages[topics.TF]])
    assert np.all(tf[0::2] == tf[1::2]) and np.all(np.diff(tf[0::2]) == CONTROL_PERIOD_NS)
    for topic in (topics.POSE, topics.TRUTH_POSE, topics.TF):
        for t, m in messages[topic]:
            assert m["timestamp"] == {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def test_logged_values_are_the_flight_stacks(hover_log):
    """The last step's truth and voltages as the vehicle had them (to float32's 7 digits); pose updates
    every second step carry innovations, the others null; the hover's control output is running."""
    path, _, _, _, last, _ = hover_log
    _, messages = read(path)
    truth = messages[topics.TRUTH][-1][1]
    np.testing.assert_allclose(truth["position"] + truth["velocity"] + truth["quaternion"],
                               last["truth"][0:10], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(messages[topics.CONTROL][-1][1]["volts"], last["volts"], rtol=1e-6)
    assert truth["position"][2] == pytest.approx(1.08, abs=0.05)  # hovering 1 m above its 8 cm rest height
    innovations = [m["innovation"] for _, m in messages[topics.EKF2]]
    assert {i is None for i in innovations[::2]} != {i is None for i in innovations[1::2]}
    assert max(abs(v) for i in innovations if i for v in i) < 0.05  # m
    reference = messages[topics.REFERENCE][-1][1]
    assert reference["phase"] == "hold" and reference["target"][2] == pytest.approx(1.08, abs=0.01)
    control = messages[topics.CONTROL][-1][1]
    assert control["lift"] == pytest.approx(1.4 * 9.81, rel=0.05) and min(control["rotor_speed_ref"]) > 300
    first = messages[topics.CONTROL][0][1]
    assert first["lift"] == 0.0 and first["volts"] == [0.0] * 4  # disarmed on the floor


def test_metadata_params_mission_and_status(hover_log):
    path, _, _, _, _, registry = hover_log
    metadata, messages = read(path)
    record = metadata[topics.METADATA_NAME]
    assert set(record) == set(topics.METADATA_KEYS)
    assert record["seed"] == "3" and record["vehicle_id"] == "7" and record["parameter_file"] == "params.json"
    assert re.fullmatch(r"\d+\.\d+\.\d+.*", record["software_version"])
    params = messages[topics.PARAMS]
    assert params[0][1]["initial"] and params[0][1]["values"].keys() == set(registry.names())
    assert params[0][1]["values"]["BS_POS_A1"] == 0.7
    assert [m for _, m in params[1:]] == [{"values": {"BS_POS_A1": 0.8}, "initial": False}]
    assert params[1][0] == pytest.approx(3.02e9, abs=2e7)
    (_, mission), = messages[topics.MISSION]
    assert mission["items"] == [{"kind": "takeoff", "position": [0.0, 0.0, 1.0], "yaw": 0.0, "tag": -1}]
    assert [m["event"] for _, m in messages[topics.STATUS]] == ["start", "armed, mode TAKEOFF, landed state TAKEOFF"]
    ((t, line),) = messages[topics.LOG]
    assert line["message"] == "take-off" and line["name"] == "vehicle-7" and t == pytest.approx(1.0e9, abs=2e7)


@pytest.fixture
def sitl(tmp_path):
    sim = Sitl(1, speed=0.0, gcs=[], base_port=_free_udp_port(), data_dir=tmp_path, log_dir=tmp_path / "logs")
    yield sim
    sim.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(sim: Sitl, seconds: float, until=None) -> None:
    for _ in range(int(seconds * 100)):
        sim.step()
        if until is not None and until():
            return


def test_sitl_writes_one_log_per_flight_from_arming_to_disarming(sitl):
    """Two flights (a take-off, hover and landing; then arming and disarming on the floor): two files in
    LOG_DIR/vehicle-1, each a complete log of its own steps with the status changes and log lines."""
    vehicle = sitl.vehicles[0]
    c = vehicle.commander
    assert vehicle.log_dir == sitl.vehicles[0].endpoint.log_dir and vehicle.log_dir.name == "vehicle-1"
    _run(sitl, 3.0)
    assert c.arm().accepted
    armed_at = sitl.steps
    _run(sitl, 0.1)
    assert c.takeoff(1.0).accepted
    _run(sitl, 5.0)
    vehicle.vehicle.stack.params.set("BS_POS_A2", 0.6, in_flight=True)
    _run(sitl, 1.0)
    assert c.land().accepted
    _run(sitl, 20.0, until=lambda: not c.armed)
    first_steps = sitl.steps - armed_at
    assert not c.armed and vehicle.flight_log is None
    _run(sitl, 1.0)
    assert c.arm().accepted
    _run(sitl, 0.5)
    assert c.disarm().accepted
    _run(sitl, 0.5)

    files = sorted(vehicle.log_dir.glob("*.mcap"))
    assert [re.fullmatch(r"\d{8}T\d{6}Z-flight(\d+)\.mcap", f.name).group(1) for f in files] == ["1", "2"]
    for path, steps in zip(files, (first_steps, 51)):
        metadata, messages = read(path)
        assert metadata[topics.METADATA_NAME]["parameter_file"] == str(vehicle.param_file)
        for topic in topics.PER_STEP:
            assert len(messages[topic]) == steps, (path.name, topic)
        for topic, rows in messages.items():
            for _, message in rows:
                VALIDATORS[topic].validate(message)
        status = [m for _, m in messages[topics.STATUS]]
        assert status[0]["event"] == "armed" and status[0]["armed"]
        assert status[-1]["event"].startswith("disarmed") and not status[-1]["armed"]
        lines = [m["message"] for _, m in messages[topics.LOG]]
        assert "armed" in lines and any(line.startswith("disarmed") for line in lines)
    _, first = read(files[0])
    assert [m["event"] for _, m in first[topics.STATUS]] == [
        "armed", "mode TAKEOFF, landed state TAKEOFF", "mode HOLD, landed state IN_AIR",
        "mode LAND, landed state LANDING", "landed state ON_GROUND", "disarmed, mode HOLD"]
    assert any(m["level"] == 2 and m["message"] == "mode TAKEOFF" for _, m in first[topics.LOG])
    changes = [m["values"] for _, m in first[topics.PARAMS] if not m["initial"]]
    assert changes == [{"BS_POS_A2": 0.6}]
    assert max(m["position"][2] for _, m in first[topics.TRUTH]) > 1.0


def test_sitl_logs_a_mission_change_in_flight(sitl):
    vehicle = sitl.vehicles[0]
    c = vehicle.commander
    _run(sitl, 3.0)
    assert c.arm().accepted
    _run(sitl, 0.2)
    c.set_mission([MissionItem.waypoint(0.5, 0.0, 1.0, 0.0, 0)])
    _run(sitl, 0.2)
    c.disarm()
    _run(sitl, 0.1)
    (path,) = vehicle.log_dir.glob("*.mcap")
    _, messages = read(path)
    missions = [m["items"] for _, m in messages[topics.MISSION]]
    assert missions == [[], [{"kind": "waypoint", "position": [0.5, 0.0, 1.0], "yaw": 0.0, "tag": 0}]]


CRASHING_FLIGHT = """
import os, signal, sys, time
import numpy as np
from quadstack.flight_log import FlightLogger
from quadstack.lockstep import LockstepVehicle
vehicle = LockstepVehicle(np.random.SeedSequence(1))
log = FlightLogger(sys.argv[1], 1, 1, None, vehicle.stack.params)
for k in range(120):  # 1.2 s in real time
    vehicle.step()
    log.step(vehicle)
    time.sleep(0.01)
print(log.rows, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.e2e
def test_a_killed_flight_process_leaves_a_complete_log_with_every_row_it_published(tmp_path):
    """SIGKILL: the writer sees the pipe end, drains the shared ring and finishes the file; no row the flight
    published (each step publishes its row) is lost."""
    path = tmp_path / "killed.mcap"
    run = subprocess.run([sys.executable, "-c", CRASHING_FLIGHT, str(path)], capture_output=True, text=True)
    assert run.returncode == -signal.SIGKILL, run.stderr
    rows = int(run.stdout)
    deadline = time.monotonic() + 10.0  # the orphaned writer finishes on its own
    while not (path.exists() and path.read_bytes()[-len(MAGIC):] == MAGIC) and time.monotonic() < deadline:
        time.sleep(0.05)
    _, messages = read(path)
    assert rows > 100
    assert len(messages[topics.TRUTH]) == rows


def test_the_gathered_views_fill_the_row_fields_between_truth_and_target():
    vehicle = LockstepVehicle(np.random.SeedSequence(1))
    for _ in range(3):
        vehicle.step()
    views = gathered_views(vehicle)
    assert all(v.ndim == 1 and v.dtype == np.float64 for v in views)
    span = STEP_RECORD.gathered_span
    assert sum(v.size for v in views) == span.stop - span.start


def _fly(vehicle: LockstepVehicle, log: FlightLogger, steps: int) -> None:
    for _ in range(steps):
        vehicle.step()
        log.step(vehicle)


def test_one_writer_process_writes_one_log_after_another(tmp_path):
    """The second log reuses the first's writer process and ring; each file holds its own flight only, and a
    closed logger's later steps and events reach neither."""
    vehicle = LockstepVehicle(np.random.SeedSequence(5))
    first = FlightLogger(tmp_path / "first.mcap", 5, 1, None, vehicle.stack.params, vehicle.time_ns)
    _fly(vehicle, first, 300)
    writer = first._log._writer.process
    first.close()
    first.close()  # closing twice is harmless
    rows = first.rows
    second = FlightLogger(tmp_path / "second.mcap", 5, 1, None, vehicle.stack.params, vehicle.time_ns)
    assert second._log._writer.process is writer
    start = vehicle.time_ns
    for _ in range(200):
        vehicle.step()
        second.step(vehicle)
        first.step(vehicle)  # detached: goes nowhere
    first.log_line(2, "after close")
    second.close()
    assert second.rows == 200
    _, one = read(tmp_path / "first.mcap")
    _, two = read(tmp_path / "second.mcap")
    assert len(one[topics.TRUTH]) == rows
    assert len(two[topics.TRUTH]) == 200
    assert two[topics.TRUTH][0][0] == start + CONTROL_PERIOD_NS
    assert not any(m["message"] == "after close" for log in (one, two) for _, m in log[topics.LOG])


def test_a_flight_waits_for_a_stalled_writer_instead_of_losing_rows(tmp_path):
    """The writer stopped (SIGSTOP) for 0.5 s while the flight logs more rows than the ring holds: the flight
    waits for room, and every row reaches the file."""
    vehicle = LockstepVehicle(np.random.SeedSequence(6))
    log = FlightLogger(tmp_path / "stalled.mcap", 6, 1, None, vehicle.stack.params, vehicle.time_ns)
    pid = log._log._writer.process.pid
    _fly(vehicle, log, 200)
    before = log.rows
    os.kill(pid, signal.SIGSTOP)
    resumed = threading.Timer(0.5, os.kill, (pid, signal.SIGCONT))
    resumed.start()
    t = time.monotonic()
    _fly(vehicle, log, RING_ROWS + 100)
    waited = time.monotonic() - t
    resumed.join()
    log.close()
    assert waited >= 0.4
    _, messages = read(tmp_path / "stalled.mcap")
    times = [t for t, _ in messages[topics.TRUTH]]
    assert len(times) == log.rows == before + RING_ROWS + 100
    assert np.all(np.diff(times) == CONTROL_PERIOD_NS)


@pytest.mark.e2e
def test_quadstack_processes_run_blas_single_threaded():
    """Importing quadstack (before numpy) keeps OpenBLAS from starting worker threads, which spun on the
    other core after every flight stack's set-up; nothing else starts a thread either."""
    script = ("import os, quadstack; from quadstack.lockstep import LockstepVehicle; LockstepVehicle(1); "
              "print(os.environ['OPENBLAS_NUM_THREADS'], len(os.listdir('/proc/self/task')))")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert run.stdout.split() == ["1", "1"]


def _flight(tmp_path, name: str, seed: int) -> tuple[LockstepVehicle, FlightLogger]:
    vehicle = LockstepVehicle(np.random.SeedSequence(seed))
    return vehicle, FlightLogger(tmp_path / name, seed, seed, None, vehicle.stack.params, vehicle.time_ns)


def test_a_pool_writes_many_vehicles_logs_at_once_each_as_it_would_alone(tmp_path):
    """Five vehicles (4 s on the floor) logged at once by a pool (start_writers(5)): at most MAX_WRITER_PROCESSES processes, each
    flight its own file, and the file of seed 12 holds, topic by topic, the messages it holds logged alone."""
    idle_before = {writer.process.pid for writer, _ in flight_log._idle_slots.get(STEP_RECORD, [])}  # earlier tests'
    flight_log.start_writers(STEP_RECORD, 5)
    flights = [_flight(tmp_path, f"pool-{seed}.mcap", seed) for seed in range(10, 15)]
    writers = {log._log._writer.process.pid for _, log in flights}
    assert len(writers - idle_before) <= min(5, flight_log.MAX_WRITER_PROCESSES)
    for _ in range(400):
        for vehicle, log in flights:
            vehicle.step()
            log.step(vehicle)
    flights[0][1].log_line(2, "only in pool-10")
    for _, log in flights:
        log.close()
    logs = {seed: read(tmp_path / f"pool-{seed}.mcap") for seed in range(10, 15)}
    for (seed, (metadata, messages)), (_, log) in zip(logs.items(), flights):
        assert metadata[topics.METADATA_NAME]["vehicle_id"] == str(seed)
        assert len(messages[topics.TRUTH]) == log.rows > 300
        assert any(m["message"] == "only in pool-10" for _, m in messages.get(topics.LOG, [])) == (seed == 10)
    vehicle, alone = _flight(tmp_path, "alone.mcap", 12)  # in a slot of the pool's, free again
    assert alone._log._writer.process.pid in writers
    _fly(vehicle, alone, 400)
    alone.close()
    _, single = read(tmp_path / "alone.mcap")
    assert logs[12][1] == single

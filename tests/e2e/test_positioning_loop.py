"""The positioning service in the loop, end to end: `quadstack sitl --positioning` simulates the sensor units
and sends their readings over UDP to `quadstack positioning serve` (which first simulates the calibration,
there being no calibration file), whose VISION_POSITION_ESTIMATEs are the vehicle's only positioning
(POS_SOURCE = 1). The ground station's own link uploads the pentagon over MAVLink and flies it."""

import json
import math
import socket
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as M
from sitl_helpers import SitlProcess, free_udp_port, start_process

from groundstation.link import GroundLink
from groundstation.mission_plan import pentagon_plan, plan_to_items
from groundstation.positioning_view import PositioningHealth
from logs import topics
from logs.reader import FlightLog
from positioning.readings_wire import MarkerReading, ReadingsFrame, decode, encode
from sim.sensor_units import corner_units, thesis_vehicle

SPEED = 0.0  # as fast as possible: the sensor units wait for the service's answer to every frame (lockstep)
PLAN = pentagon_plan()  # take-off at the centre to 3 m, the five vertices, vertex 1 again, land below it
#: The ground station's heartbeats come on the wall clock: no link-loss failsafe. The EKFs' measurement noise
#: matched to the service's poses (1.4 deg per attitude axis, 2.5 mm per position axis, measured) instead of
#: the built-in positioning's defaults (0.67 deg, 6.7 mm), as one tunes a vehicle for its positioning system.
PARAMS = {"FS_GCS_ACTION": 0}  # the EKF noise for the service comes with --positioning (sitl.SERVICE_PARAMS)
#: Wall seconds for the flight, take-off to disarmed: 211 s of vehicle time, flown slower than real time on a
#: loaded machine (the whole test took 385 s of wall time at load average 10 on 2 cores).
FLIGHT_S = 1200
#: Answers that say a request or its answer was not in time, not that it was refused: at speed 0 the vehicle's
#: 1.5 s of simulated patience for a mission item is a few wall milliseconds, which a loaded machine can leave
#: unmet, as it can the command client's 2 s of retries; the request is sent again, as a pilot would.
NOT_IN_TIME = ("no answer", "timed out", "upload failed: MAV_MISSION_OPERATION_CANCELLED")
ATTEMPTS = 5


class Tap:
    """Given every message the link receives (its recorder hook): the waypoints the vehicle reports reached,
    with the vehicle's time (ms) of the last message that carried one."""

    def __init__(self):
        self.reached: dict[int, int] = {}
        self.boot_ms = 0

    def record(self, msg, _time_ns: int) -> None:
        if msg.get_srcSystem() == 1 and hasattr(msg, "time_boot_ms"):
            self.boot_ms = msg.time_boot_ms
        if msg.get_type() == "MISSION_ITEM_REACHED" and msg.get_srcSystem() == 1:
            self.reached.setdefault(msg.seq, self.boot_ms)

    def flush_if_due(self) -> None:
        pass


def _at(t: np.ndarray, t_truth: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The true positions (n, 3) at times t (s), interpolated."""
    return np.column_stack([np.interp(t, t_truth, truth[:, k]) for k in range(3)])


def _cross_track(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Distance (m) of each point from the closed polygon through vertices (n, 3)."""
    best = np.full(len(points), np.inf)
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0)):
        t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1))
    return best


def test_pentagon_with_the_positioning_service_in_the_loop(tmp_path):
    """Every waypoint reached and the vehicle landed and disarmed, on the service's poses alone: every pose the
    flight stack fused came over MAVLink (the flight log's /sensors/positioning, external), at the units' 50 Hz
    of vehicle time; the service's poses and the vehicle's estimate both track the truth within 1 cm RMS, the
    pentagon's edges are flown within 4 cm RMS and 12 cm at worst (corners); the service reports 50 Hz, its
    latency and all four markers seen; both processes stop cleanly on SIGTERM."""
    start_wall = time.monotonic()
    tap = Tap()
    health = PositioningHealth()
    link = GroundLink(("127.0.0.1", 0), recorder=tap, on_component=health.handle)
    units, base = free_udp_port(), free_udp_port()
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "vehicle-1.json").write_text(json.dumps(PARAMS))
    gcs = f"udp:127.0.0.1:{link.address[1]}"
    service, service_output = start_process([sys.executable, "-m", "quadstack.cli", "positioning", "serve",
                                             "--listen", f"udp:127.0.0.1:{units}", "--vehicle",
                                             f"1=udp:127.0.0.1:{base + 1}", "--gcs", gcs, "--data-dir", str(tmp_path)],
                                            "quadstack positioning: serving")
    proc, output = start_process([sys.executable, "-m", "quadstack.cli", "sitl", "--speed", str(SPEED), "--base-port",
                                  str(base), "--data-dir", str(tmp_path), "--log-dir", str(tmp_path / "logs"), "--gcs",
                                  gcs, "--positioning", f"udp:127.0.0.1:{units}"], "quadstack sitl:")
    sitl = SitlProcess(proc, base, tmp_path, output)
    try:
        assert (tmp_path / "positioning" / "calibration.json").exists()

        def run_until(predicate, wall_s: float):
            end = time.monotonic() + wall_s
            while time.monotonic() < end:
                link.poll()
                if predicate():
                    return True
                time.sleep(0.002)
            return False

        def answered(start) -> list[str]:
            """start(done) sends a request whose done(result, text) reports the answer; sent again while the
            answer is one of NOT_IN_TIME, at most ATTEMPTS times. Every attempt's text."""
            texts: list[str] = []
            while len(texts) < ATTEMPTS and (not texts or texts[-1].startswith(NOT_IN_TIME)):
                answer = []
                start(lambda _result, text: answer.append(text))
                assert run_until(lambda: answer, 120), texts
                texts.append(answer[0])
            return texts

        assert run_until(lambda: 1 in link.vehicles and link.vehicles[1].state.prearm_ok, 120), "never armable"
        v = link.vehicles[1]
        upload = answered(lambda done: v.missions.upload(plan_to_items(PLAN), time.monotonic(), done))
        assert upload[-1] == "uploaded 8 items", upload
        arm = answered(lambda done: v.commands.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], time.monotonic(), done))
        assert arm[-1] == "accepted", arm
        mission = answered(lambda done: v.commands.command(  # PX4 AUTO.MISSION
            M.MAV_CMD_DO_SET_MODE, [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4], time.monotonic(), done))
        assert mission[-1] == "accepted", mission
        assert run_until(lambda: v.state.armed, 60)
        flown = run_until(lambda: not v.state.armed and v.state.landed == "on ground", FLIGHT_S)
        texts = [line.text for line in v.state.statustext]
        service_health = (health.rate_hz, health.latency_ms, health.vehicles.get(1))
    finally:
        link.close()
        code, sitl_out = sitl.stop()
        if service.poll() is None:
            service.terminate()
        service.wait(timeout=60)
        service_rest = service_output.finish()
    wall_s = time.monotonic() - start_wall
    assert flown, (tap.reached, texts[-10:], sitl_out[-2000:], service_rest[-2000:])
    print(f"\nattempts: upload {upload}, arm {arm}, mission mode {mission}")
    assert code == 0, sitl_out
    assert service.returncode == 0 and "quadstack positioning: stopped after" in service_rest, service_rest

    waypoints = [seq for seq, wp in enumerate(PLAN) if wp.kind == "waypoint"]
    assert set(waypoints) <= set(tap.reached), (tap.reached, texts[-10:])

    (path,) = (tmp_path / "logs" / "vehicle-1").glob("*.mcap")
    log = FlightLog(path)
    t_truth, truth = log.column(topics.TRUTH, "position")
    t_est, estimate = log.column(topics.ESTIMATE, "position")
    t_pos, measured = log.column(topics.POSITIONING, "position")
    _, external = log.column(topics.POSITIONING, "external")
    assert external.all() and len(measured) > 0
    rate_hz = len(t_pos) / (t_truth[-1] - t_truth[0])
    assert rate_hz > 0.95 * 50, (rate_hz, [line for line in sitl_out.splitlines() if "did not answer" in line])
    est_err = np.linalg.norm(estimate - _at(t_est, t_truth, truth), axis=1)
    pos_err = np.linalg.norm(measured - _at(t_pos, t_truth, truth), axis=1)
    est_rms, pos_rms = math.sqrt(np.mean(est_err**2)), math.sqrt(np.mean(pos_err**2))

    vertices = np.array([wp.position for wp in PLAN[1:6]])
    start_s, end_s = tap.reached[1] / 1000, tap.reached[6] / 1000  # vertex 1 to vertex 1 again
    on_edges = (t_truth >= start_s) & (t_truth <= end_s)
    cross = _cross_track(truth[on_edges], vertices)
    rate, latency, vehicle = service_health
    print(f"\npentagon with the service in the loop at speed {SPEED:g}: {len(tap.reached)} items reached, landed; "
          f"cross-track {100 * math.sqrt(np.mean(cross**2)):.1f} cm RMS / {100 * cross.max():.1f} cm max; "
          f"service poses vs truth {1000 * pos_rms:.1f} mm RMS, estimate vs truth {1000 * est_rms:.1f} mm RMS; "
          f"{rate_hz:.1f} poses per s of vehicle time; service health {rate:.1f} Hz, latency {latency:.2f} ms, "
          f"markers {vehicle.markers_seen() if vehicle else '-'}; {t_truth[-1] - t_truth[0]:.0f} s flown in "
          f"{wall_s:.0f} s wall")
    assert pos_rms < 0.01 and est_rms < 0.01, (pos_rms, est_rms)
    assert on_edges.sum() > 100 and math.sqrt(np.mean(cross**2)) < 0.04 and cross.max() < 0.12, cross.max()
    assert rate > 45 and 0 < latency < 20 and vehicle is not None and vehicle.markers_seen() == 4, service_health


def test_two_workers_serve_their_vehicles_and_stop(tmp_path):
    """`positioning serve --workers 2` deals vehicles 1 and 2 to two worker processes behind one address:
    the units' frames of an instant bring each vehicle its pose, each unit one answer; SIGTERM stops all."""
    cars = {k: socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for k in (1, 2)}
    unit = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in [unit, *cars.values()]:
        s.bind(("127.0.0.1", 0))
        s.settimeout(60)  # wall seconds: generous for a loaded machine
    cmd = [sys.executable, "-m", "quadstack.cli", "positioning", "serve", "--listen", "udp:127.0.0.1:0", "--workers",
           "2", "--gcs", "udp:127.0.0.1:9", "--data-dir", str(tmp_path)]
    cmd += [f"--vehicle={k}=udp:127.0.0.1:{s.getsockname()[1]}" for k, s in cars.items()]
    service, output = start_process(cmd, "quadstack positioning: serving")
    try:
        ready = output.wait_for("quadstack positioning: serving", 0)
        assert "2 workers" in ready
        port = int(ready.split("units on udp 127.0.0.1:")[1].split(";")[0])
        rng = np.random.default_rng(1)
        for u in corner_units():
            readings = [r for k in (1, 2) for r in u.observe(None, thesis_vehicle(k - 1),
                                                             np.array([k - 1.5, 0.0, 1.5]), np.eye(3), rng)[0]]
            unit.sendto(encode(ReadingsFrame(u.unit_id, 0, 20_000_000, tuple(MarkerReading(*r[1:]) for r in readings))),
                        ("127.0.0.1", port))
        answers = sorted(decode(unit.recv(65535)).unit_id for _ in range(4))
        assert answers == [0, 1, 2, 3]
        mav = M.MAVLink(None)
        for k, s in cars.items():
            kinds = set()
            while "VISION_POSITION_ESTIMATE" not in kinds:
                kinds |= {m.get_type() for m in mav.parse_buffer(s.recv(65535)) or []}
    finally:
        service.terminate()
        service.wait(timeout=60)
        out = output.finish()
        for s in [unit, *cars.values()]:
            s.close()
    assert service.returncode == 0 and "stopped after 2 poses (2 workers" in out, out

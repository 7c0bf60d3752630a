"""`quadstack sitl`: N simulated vehicles, each a MAVLink 2 system on its own UDP port, in real time,
X times real time, or as fast as possible. Physics and flight stacks run in lockstep; time inside each
vehicle (failsafes, retransmissions) is simulation time.

Ports: vehicle k (1-based; MAVLink system id k up to 254, then again from 1: mavlink_system_id) binds
127.0.0.1:(base_port + k) and sends to every --gcs address and to whoever talks to it; one epoll waits on all
the vehicles' sockets. Parameters are saved to DATA_DIR/params/vehicle-K.json on every change and at
exit, and loaded at start. With a log directory, each flight (arm to disarm) of vehicle k is an MCAP flight
log (logs/flight_log.py) LOG_DIR/vehicle-K/{UTC start}-flight{N}.mcap. With --positioning udp:HOST:PORT the
room's sensor units read every vehicle every 20 ms of simulated time and send their frames to the positioning
service there (quadstack/unit_emitter.py), and the vehicles fuse its poses (POS_SOURCE = 1 at start). SIGINT
and SIGTERM stop the loop; files are written and sockets closed. Vehicle k's MAVLink signing key is kept in
DATA_DIR/params/vehicle-K.key (flightstack/mavlink/signing.py).
"""

import json
import logging
import math
import signal
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from time import perf_counter_ns, thread_time_ns  # the loop's statistics: not the pacing's clock
from typing import Callable

import numpy as np

from flightstack.commander import Commander
from flightstack.mavlink.endpoint import VehicleEndpoint
from flightstack.mavlink.udp import UdpLink, UdpPoller
from flightstack.params import ParamError, ParamRegistry
from quadstack.addresses import send_address
from quadstack.commands.arguments import gust_seed
from quadstack.flight_log import FlightLogger, log_level, start_writers
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepFleet, compile_kernels
from quadstack.sitl_truth import TruthRecorder
from quadstack.unit_emitter import sitl_units
from sim import dynamics
from sim.gusts import Gusts
from sim.vehicle_model import QuadrotorParams

_log = logging.getLogger(__name__)
DEFAULT_BASE_PORT = 14600
DEFAULT_GCS = "udp:127.0.0.1:14550"
SPAWN_SPACING = 1.0  # m between vehicles on the floor
#: Wall seconds the loop may fall behind its real-time schedule and make up by running flat out. A loaded machine
#: slows simulated time down instead: a burst through the lost time would pass tens of simulated seconds between
#: two of a ground station's wall-clock heartbeats and trip the link-loss failsafe.
MAX_LAG_S = 0.25


#: MAVLink's system ids of vehicles: 1-254 (0 is broadcast, 255 a ground station's).
MAX_SYSTEM_ID = 254


def mavlink_system_id(vehicle: int) -> int:
    """Vehicle K's MAVLink system id: K up to MAX_SYSTEM_ID, then again from 1 (a MAVLink network has no more
    ids): vehicles 1 and 255 share id 1 and are told apart by their ports."""
    return (vehicle - 1) % MAX_SYSTEM_ID + 1


def spawn_positions(n: int) -> list[tuple[float, float]]:
    """A centred grid, SPAWN_SPACING apart: 25 vehicles fill +-2 m of the 6 m room."""
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    return [((k % cols - (cols - 1) / 2) * SPAWN_SPACING, (k // cols - (rows - 1) / 2) * SPAWN_SPACING) for k in range(n)]


class SitlError(Exception):
    """A vehicle that cannot start (its UDP port taken); the message is one line."""


class _Endpoint(VehicleEndpoint):
    """The vehicle's MAVLink endpoint; every STATUSTEXT it sends also goes to on_statustext(severity, text)."""

    on_statustext: Callable[[int, str], None] | None = None

    def statustext(self, severity: int, text: str) -> None:
        super().statustext(severity, text)
        if self.on_statustext is not None:
            self.on_statustext(severity, text)


class SitlVehicle:
    """One vehicle: world + flight stack + commander + MAVLink endpoint + UDP socket + parameter file, and
    with a log_dir its flight logs (one plain MCAP file per flight in log_dir)."""

    def __init__(self, system_id: int, seed: int, spawn_xy, data_dir: Path, bind: tuple[str, int], targets,
                 log_dir: Path | None = None, gust_seed: int | None = None, fleet: LockstepFleet | None = None):
        """The vehicle's world and flight stack are the next row of `fleet`, which steps them (Sitl.step); without
        one, a fleet of its own (and `step` steps it)."""
        self.system_id = system_id
        self.seed = seed
        self.param_file = data_dir / "params" / f"vehicle-{system_id}.json"
        self.log_dir = None if log_dir is None else Path(log_dir) / f"vehicle-{system_id}"
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        self.flight_log: FlightLogger | None = None  # open from arming to disarming
        self._logged_mission: list | None = None
        registry = ParamRegistry()
        self.load_warnings = load_params(registry, self.param_file)
        p = dynamics.as_params(QuadrotorParams())
        fleet = LockstepFleet(1) if fleet is None else fleet
        self.vehicle = fleet.add(np.random.SeedSequence([seed, system_id]), registry,
                                 initial_state=dynamics.initial_state(p, (spawn_xy[0], spawn_xy[1], None)),
                                 gusts=None if gust_seed is None else Gusts([gust_seed, system_id]))
        self.commander = Commander(self.vehicle.stack)
        self.endpoint = _Endpoint(mavlink_system_id(system_id), self.commander,
                                  on_param_change=lambda name, value: self.save_params())
        self.endpoint.on_statustext = self._statustext
        self.endpoint.log_dir = self.log_dir  # what LOG_REQUEST_LIST serves
        self.endpoint.signing.use_key_file(data_dir / "params" / f"vehicle-{system_id}.key")
        try:
            self.link = UdpLink(self.endpoint, bind, targets)
        except (OSError, OverflowError) as err:  # the port is taken, or beyond 65535
            raise SitlError(f"vehicle {system_id}: udp {bind[0]}:{bind[1]}: {getattr(err, 'strerror', None) or err}") \
                from err

    def step(self) -> None:
        """One control period of this vehicle alone (the rest of its fleet stands still): tests and tools."""
        self.before_step()
        v = self.vehicle
        v.step(v.pose_external, v.external_pose)
        self.after_step()

    def before_step(self) -> None:
        """Before the fleet's step: the flight log opened on arming, the pose source chosen (POS_SOURCE)."""
        v, c = self.vehicle, self.commander
        if self.log_dir is not None and self.flight_log is None and c.armed:
            self._open_flight_log()
        v.use_external(v.stack.params["POS_SOURCE"] == 1, self.endpoint.external_pose)

    def after_step(self) -> None:
        """After the fleet's step: the commander, the flight log, the endpoint's tick."""
        v, ep, c = self.vehicle, self.endpoint, self.commander
        now = v.time_ns
        if v.last_pose_ns is not None:
            c.pose_received(v.last_pose_ns)
        c.update(now)
        log = self.flight_log
        if log is not None:
            log.step(v)
            log.status(c.mode.value, c.armed, c.landed_state.name, c.failsafe)
            if c.mission is not self._logged_mission:
                self._logged_mission = c.mission
                log.mission(c.mission)
        ep.tick(now)  # STATUSTEXT of this step's notices, into the log too
        if log is not None and not c.armed:
            self._close_flight_log()

    # ----- flight logs -----
    def _open_flight_log(self) -> None:
        flight = len(list(self.log_dir.glob("*-flight*.mcap"))) + 1
        path = self.log_dir / f"{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}-flight{flight}.mcap"
        c = self.commander
        self.flight_log = FlightLogger(path, self.seed, self.system_id, self.param_file, self.vehicle.stack.params,
                                       self.vehicle.time_ns)
        self.flight_log.status(c.mode.value, c.armed, c.landed_state.name, c.failsafe, "armed")
        self._logged_mission = c.mission
        self.flight_log.mission(c.mission)

    def _close_flight_log(self) -> None:
        log, self.flight_log = self.flight_log, None
        try:
            log.close()
        except RuntimeError as err:  # a lost log must not take the vehicle down
            _log.error("vehicle %d: %s", self.system_id, err)

    def _statustext(self, severity: int, text: str) -> None:
        if self.flight_log is not None:
            self.flight_log.log_line(log_level(severity), text)

    def save_params(self) -> None:
        self.param_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.param_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.vehicle.stack.params.values(), indent=1) + "\n")
        tmp.replace(self.param_file)

    def close(self) -> None:
        self.save_params()
        self.endpoint.signing.save()
        if self.flight_log is not None:
            self._close_flight_log()
        self.link.close()


def load_params(registry: ParamRegistry, path: Path) -> list[str]:
    """Apply a saved parameter file; returns warnings for entries that are unknown or refused. SitlError (one
    line) if the file is not a JSON object of names and numbers: a vehicle does not fly on defaults its operator
    did not choose."""
    if not path.exists():
        return []
    try:
        saved = json.loads(path.read_bytes())
    except (OSError, ValueError) as err:  # unreadable, not UTF-8, not JSON
        raise SitlError(f"{path}: not a parameter file ({err}); fix or remove it") from None
    if not isinstance(saved, dict):
        raise SitlError(f"{path}: not a parameter file (a JSON object of NAME: value expected); fix or remove it")
    warnings = []
    for name, value in saved.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            warnings.append(f"{path}: {name}: {value!r} is not a number, ignored")
            continue
        try:
            registry.set(name, value)
        except ParamError as err:
            warnings.append(f"{path}: {err}")
    return warnings


#: What a vehicle flies with when the positioning service feeds it: its poses (POS_SOURCE = 1), with the EKFs'
#: measurement noise matched to the service's (attitude 1.4 deg per axis where the built-in stand-in has
#: 0.67; position 5.4 mm). With the defaults the pentagon's cross-track error is 3.9 cm RMS / 13.3 cm max,
#: with these 2.7 / 8.0 cm (tests/e2e/test_positioning_loop.py).
SERVICE_PARAMS = {"POS_SOURCE": 1, "EKF1_ATT_MSD": 0.025, "EKF2_POS_MSD": 0.003}


class Sitl:
    def __init__(self, vehicles: int = 1, speed: float = 1.0, gcs: list[str] | None = None, seed: int = 1,
                 base_port: int = DEFAULT_BASE_PORT, data_dir: Path = Path("var"), host: str = "127.0.0.1",
                 log_dir: Path | None = None, positioning: str | None = None, gust_seed: int | None = None,
                 truth: Path | None = None):
        """gust_seed: every vehicle flies in indoor airflow (sim/gusts.py), vehicle K's of [gust_seed, K].
        positioning: 'udp:HOST:PORT' of the positioning service: the sensor units are simulated and send it
        their readings (quadstack/unit_emitter.py), and every vehicle starts with SERVICE_PARAMS (POS_SOURCE = 1,
        fusing the service's poses, and EKF measurement noise matched to them), whatever its parameter file
        says. truth: a file for the vehicles' true positions (quadstack/sitl_truth.py)."""
        self.speed = speed
        if log_dir is not None:  # a log slot per vehicle, now: forking a writer when arming would stall the loop
            start_writers(vehicles)  # (and before the sockets exist, which the writers would inherit)
        targets = [send_address(a) for a in (gcs if gcs is not None else [DEFAULT_GCS])]
        self.fleet = LockstepFleet(vehicles)
        self.vehicles = []
        for k, xy in enumerate(spawn_positions(vehicles)):
            try:
                self.vehicles.append(SitlVehicle(k + 1, seed, xy, Path(data_dir), (host, base_port + k + 1), targets,
                                                 log_dir, gust_seed, self.fleet))
            except SitlError:
                for v in self.vehicles:
                    v.link.close()
                raise
        self.poller = UdpPoller([v.link for v in self.vehicles])
        self.units = None if positioning is None else sitl_units(send_address(positioning),
                                                                 [v.system_id for v in self.vehicles], seed)
        for v in self.vehicles:
            if positioning is not None:
                for name, value in SERVICE_PARAMS.items():
                    v.vehicle.stack.params.set(name, value)
            elif v.vehicle.stack.params["POS_SOURCE"] == 1:
                v.load_warnings.append(f"vehicle {v.system_id}: POS_SOURCE = 1 from {v.param_file}, and no "
                                       "--positioning: it fuses only poses sent to it over MAVLink")
        self.truth = None if truth is None else TruthRecorder(truth, [v.system_id for v in self.vehicles])
        self.running = False
        self.steps = 0
        self.late_steps = 0  # steps that started after their real-time slot (speed > 0)
        self.busy_ns = 0  # wall time in `step`: the rest of the loop's time is its sleep
        self.busy_cpu_ns = 0  # CPU time in `step`: less than busy_ns when other processes had the core
        self.stepping_ns = 0  # wall time in the fleet's step (flight stacks and worlds, LockstepFleet.step)
        self.steps_counted = 0  # steps before the loop's statistics began (reset_loop_stats)

    @property
    def sim_time_s(self) -> float:
        return self.steps * CONTROL_PERIOD_NS * 1e-9

    def step(self) -> None:
        start, cpu = perf_counter_ns(), thread_time_ns()
        self.poller.poll()  # the sockets with datagrams waiting, into their endpoints
        for v in self.vehicles:
            v.before_step()
        stepping = perf_counter_ns()
        self.fleet.step()
        self.stepping_ns += perf_counter_ns() - stepping
        for v in self.vehicles:
            v.after_step()
        if self.units is not None:
            self.units.step(self.vehicles[0].vehicle.time_ns, {v.system_id: v.vehicle.world.state for v in self.vehicles})
        for v in self.vehicles:
            if v.endpoint.outbox:
                v.link.flush()
        if self.truth is not None:
            self.truth.record(self.vehicles[0].vehicle.time_ns * 1e-9, self.fleet.worlds.state[:, dynamics.POS])
        self.steps += 1
        self.busy_ns += perf_counter_ns() - start
        self.busy_cpu_ns += thread_time_ns() - cpu

    def reset_loop_stats(self) -> None:
        """Count the loop's steps, late steps and times from now (not the first step's compilation)."""
        self.steps_counted, self.late_steps, self.busy_ns, self.busy_cpu_ns, self.stepping_ns = self.steps, 0, 0, 0, 0

    def loop_stats(self, wall_s: float) -> dict:
        """What the loop did since reset_loop_stats, in `wall_s` wall seconds: its real-time factor, the share of
        steps late, and the time per vehicle-step (us) in the fleet's stepping (LockstepFleet.step) and in
        the rest of `step` (MAVLink, commander, flight logs, sensor units): wall time, and CPU time (`step`'s
        CPU time shared out as its wall time is: on a busy machine the wall time holds other processes' turns)."""
        steps = max(self.steps - self.steps_counted, 1)
        vehicle_steps = steps * len(self.vehicles)
        stepping_ns = self.stepping_ns
        share = stepping_ns / self.busy_ns if self.busy_ns else 0.0  # of `step`'s time, in the stepping
        return {"steps": steps, "late_steps": self.late_steps,
                "late_step_fraction": round(self.late_steps / steps, 4),
                "realtime_factor": round(steps * CONTROL_PERIOD_NS * 1e-9 / wall_s, 3) if wall_s > 0 else None,
                "stepping_us_per_vehicle_step": round(stepping_ns / vehicle_steps / 1e3, 2),
                "rest_us_per_vehicle_step": round((self.busy_ns - stepping_ns) / vehicle_steps / 1e3, 2),
                "stepping_cpu_us_per_vehicle_step": round(self.busy_cpu_ns * share / vehicle_steps / 1e3, 2),
                "rest_cpu_us_per_vehicle_step": round(self.busy_cpu_ns * (1 - share) / vehicle_steps / 1e3, 2)}

    def run(self, duration_s: float | None = None) -> None:
        """Step until stopped (signal or `stop`) or `duration_s` of simulated time."""
        self.running = True
        dt = CONTROL_PERIOD_NS * 1e-9
        start = time.monotonic()
        first = self.steps
        while self.running and (duration_s is None or self.sim_time_s < duration_s):
            self.step()
            if self.speed > 0:
                due = start + (self.steps - first) * dt / self.speed
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -dt:
                    self.late_steps += 1
                    if wait < -MAX_LAG_S:  # fallen behind: slow down from here rather than burst to catch up
                        start, first = time.monotonic(), self.steps
        self.running = False

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        self.poller.close()
        for v in self.vehicles:
            v.close()
        if self.units is not None:
            self.units.close()
        if self.truth is not None:
            self.truth.close()


def main(args) -> int:
    """`quadstack sitl`; a vehicle that cannot start is one line on stderr and exit status 2."""
    try:
        sitl = Sitl(args.vehicles, args.speed, args.gcs or None, args.seed, args.base_port, Path(args.data_dir),
                    log_dir=Path(args.log_dir) if args.log_dir else None, positioning=args.positioning,
                    gust_seed=gust_seed(args), truth=Path(args.truth) if args.truth else None)
    except SitlError as err:
        print(f"quadstack sitl: {err}", file=sys.stderr, flush=True)
        return 2
    compile_kernels()  # the whole flight loop, take-off included: a cold numba cache stalls no vehicle mid-flight
    for v in sitl.vehicles:
        for w in v.load_warnings:
            print(w, file=sys.stderr)
    signal.signal(signal.SIGINT, sitl.stop)
    signal.signal(signal.SIGTERM, sitl.stop)
    sitl.step()  # compiles (or loads) the numba kernels before we say we are ready: tens of seconds when cold
    ports = ", ".join(f"{v.system_id}: udp {v.link.address[0]}:{v.link.address[1]}" for v in sitl.vehicles)
    if len(sitl.vehicles) > MAX_SYSTEM_ID:
        ports += f"; MAVLink system ids repeat after {MAX_SYSTEM_ID}: vehicle K is system (K - 1) % 254 + 1"

    print(f"quadstack sitl: {len(sitl.vehicles)} vehicle(s) ({ports}); sending to "
          f"{', '.join(args.gcs or [DEFAULT_GCS])}; speed {'max' if args.speed <= 0 else args.speed}"
          f"{f'; sensor units to {args.positioning}' if args.positioning else ''}", flush=True)
    sitl.reset_loop_stats()
    start, cpu = time.monotonic(), time.process_time()
    try:
        sitl.run(args.duration)
    finally:
        wall = time.monotonic() - start
        stats = sitl.loop_stats(wall)
        stats["cpu_fraction"] = round((time.process_time() - cpu) / wall, 3)  # CPU s per wall s: not the sleep
        sitl.close()
    print(f"quadstack sitl: stopped after {sitl.sim_time_s:.1f} s simulated; parameters saved", flush=True)
    print(f"quadstack sitl: loop {json.dumps(stats)}", flush=True)
    return 0

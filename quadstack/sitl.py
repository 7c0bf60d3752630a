"""`quadstack sitl`: N simulated vehicles, each a MAVLink 2 system on its own UDP port, in real time,
X times real time, or as fast as possible. Physics and flight stacks run in lockstep; time inside each
vehicle (failsafes, retransmissions) is simulation time.

Ports: vehicle k (system id k, 1-based) binds 127.0.0.1:(base_port + k) and sends to every --gcs address
and to whoever talks to it. Parameters are saved to DATA_DIR/params/vehicle-K.json on every change and at
exit, and loaded at start. SIGINT and SIGTERM stop the loop; files are written and sockets closed.
"""

import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from flightstack.commander import Commander
from flightstack.mavlink.udp import UdpLink, parse_address
from flightstack.mavlink.vehicle import VehicleEndpoint
from flightstack.params import ParamError, ParamRegistry
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle
from sim import dynamics
from sim.vehicle_model import QuadrotorParams
from sim.world import World

DEFAULT_BASE_PORT = 14600
DEFAULT_GCS = "udp:127.0.0.1:14550"
SPAWN_SPACING = 1.0  # m between vehicles on the floor


def spawn_positions(n: int) -> list[tuple[float, float]]:
    """A centred grid, SPAWN_SPACING apart: 25 vehicles fill +-2 m of the 6 m room."""
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    return [((k % cols - (cols - 1) / 2) * SPAWN_SPACING, (k // cols - (rows - 1) / 2) * SPAWN_SPACING) for k in range(n)]


class SitlVehicle:
    """One vehicle: world + flight stack + commander + MAVLink endpoint + UDP socket + parameter file."""

    def __init__(self, system_id: int, seed: int, spawn_xy, data_dir: Path, bind: tuple[str, int], targets):
        self.system_id = system_id
        self.param_file = data_dir / "params" / f"vehicle-{system_id}.json"
        registry = ParamRegistry()
        self.load_warnings = load_params(registry, self.param_file)
        p = dynamics.as_params(QuadrotorParams())
        world = World(np.random.SeedSequence([seed, system_id]),
                      initial_state=dynamics.initial_state(p, (spawn_xy[0], spawn_xy[1], None)))
        self.vehicle = LockstepVehicle(world=world, registry=registry)
        self.commander = Commander(self.vehicle.stack)
        self.endpoint = VehicleEndpoint(system_id, self.commander, on_param_change=lambda name, value: self.save_params())
        self.link = UdpLink(self.endpoint, bind, targets)

    def step(self) -> None:
        v, ep = self.vehicle, self.endpoint
        v.step(use_external=v.stack.params["POS_SOURCE"] == 1, external_pose=ep.external_pose)
        now = v.time_ns
        if v.last_pose_ns is not None:
            self.commander.pose_received(v.last_pose_ns)
        self.commander.update(now)
        ep.tick(now)

    def save_params(self) -> None:
        self.param_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.param_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.vehicle.stack.params.values(), indent=1) + "\n")
        tmp.replace(self.param_file)

    def close(self) -> None:
        self.save_params()
        self.link.close()


def load_params(registry: ParamRegistry, path: Path) -> list[str]:
    """Apply a saved parameter file; returns warnings for entries that are unknown or refused."""
    if not path.exists():
        return []
    warnings = []
    for name, value in json.loads(path.read_text()).items():
        try:
            registry.set(name, value)
        except ParamError as err:
            warnings.append(f"{path}: {err}")
    return warnings


class Sitl:
    def __init__(self, vehicles: int = 1, speed: float = 1.0, gcs: list[str] | None = None, seed: int = 1,
                 base_port: int = DEFAULT_BASE_PORT, data_dir: Path = Path("var"), host: str = "127.0.0.1"):
        self.speed = speed
        targets = [parse_address(a) for a in (gcs if gcs is not None else [DEFAULT_GCS])]
        self.vehicles = [SitlVehicle(k + 1, seed, xy, Path(data_dir), (host, base_port + k + 1), targets)
                         for k, xy in enumerate(spawn_positions(vehicles))]
        self.running = False
        self.steps = 0
        self.late_steps = 0  # steps that started after their real-time slot (speed > 0)

    @property
    def sim_time_s(self) -> float:
        return self.steps * CONTROL_PERIOD_NS * 1e-9

    def step(self) -> None:
        for v in self.vehicles:
            v.link.poll()
        for v in self.vehicles:
            v.step()
        for v in self.vehicles:
            v.link.flush()
        self.steps += 1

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
        self.running = False

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        for v in self.vehicles:
            v.close()


def main(args) -> int:
    sitl = Sitl(args.vehicles, args.speed, args.gcs or None, args.seed, args.base_port, Path(args.data_dir))
    for v in sitl.vehicles:
        for w in v.load_warnings:
            print(w, file=sys.stderr)
    signal.signal(signal.SIGINT, sitl.stop)
    signal.signal(signal.SIGTERM, sitl.stop)
    sitl.step()  # compiles (or loads) the numba kernels before we say we are ready: tens of seconds when cold
    ports = ", ".join(f"{v.system_id}: udp {v.link.address[0]}:{v.link.address[1]}" for v in sitl.vehicles)
    print(f"quadstack sitl: {len(sitl.vehicles)} vehicle(s) ({ports}); sending to "
          f"{', '.join(args.gcs or [DEFAULT_GCS])}; speed {'max' if args.speed <= 0 else args.speed}", flush=True)
    try:
        sitl.run(args.duration)
    finally:
        sitl.close()
    print(f"quadstack sitl: stopped after {sitl.sim_time_s:.1f} s simulated; parameters saved", flush=True)
    return 0

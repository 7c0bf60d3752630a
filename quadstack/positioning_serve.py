"""`quadstack positioning serve`: the positioning service as a process (positioning/service_link.py's loop).

It reads the units' frames on --listen (default udp:127.0.0.1:14590, where `quadstack sitl --positioning`
sends), and sends each --vehicle K=udp:HOST:PORT (default 1=udp:127.0.0.1:14601) its pose at the units'
50 Hz; vehicle K's markers are quadstack.unit_emitter.marker_frequencies(K). Health goes to every --gcs
(default udp:127.0.0.1:14550). The cameras are the calibration file's (--calibration, default
DATA_DIR/positioning/calibration.json); when there is none, the simulated calibration of the SITL's room
(quadstack/positioning_calibrate.py, seed ROOM_SEED) runs first and writes it. With --workers W the vehicles
are dealt to W worker processes (this command, each serving its share) behind a Relay on --listen, which
solve their vehicles side by side (see `quadstack bench positioning-service`). SIGINT and SIGTERM stop it.
"""

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

from positioning.calibration_file import default_path, load_calibration
from positioning.service import PositioningService
from positioning.service_link import Relay, ServiceLink
from quadstack.addresses import listen_address, send_address, vehicle_address
from quadstack.positioning_calibrate import ROOM_SEED, run_calibration
from quadstack.signing_setup import key_from, signing_options
from quadstack.unit_emitter import marker_frequencies

DEFAULT_VEHICLE = "1=udp:127.0.0.1:14601"


def calibration(path: Path) -> Path:
    """The calibration file at path, made by the simulated procedure if it does not exist."""
    if not path.exists():
        print(f"quadstack positioning: no calibration at {path}; simulating the calibration procedure "
              f"(seed {ROOM_SEED})", flush=True)
        run_calibration(path, seed=ROOM_SEED)
    metadata = json.loads(path.read_text()).get("metadata", {})
    if metadata.get("simulated") and metadata.get("seed") != ROOM_SEED:
        print(f"quadstack positioning: {path} calibrates the simulated room of seed {metadata.get('seed')}, "
              f"the SITL's is seed {ROOM_SEED}", file=sys.stderr, flush=True)
    return path


def main(args) -> int:
    vehicles = dict(vehicle_address(text) for text in (args.vehicle or [DEFAULT_VEHICLE]))
    path = Path(args.calibration) if args.calibration else default_path(args.data_dir)
    try:
        cameras = load_calibration(calibration(path))
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as err:
        return _refuse(f"{path}: not a readable calibration file ({type(err).__name__}: {err})")
    gcs = args.gcs or ["udp:127.0.0.1:14550"]
    if args.workers > 1 and len(vehicles) > 1:
        return _serve_with_workers(args, vehicles, path, gcs)
    core = PositioningService(cameras, {k: marker_frequencies(k) for k in vehicles}, method=args.method)
    core.warm_up()
    try:
        link = ServiceLink(core, listen_address(args.listen), vehicles, [send_address(a) for a in gcs],
                           console=lambda line: print(f"quadstack positioning: {line}", flush=True),
                           signing_key=key_from(args.signing_passphrase, args.signing_key))
    except OSError as err:
        return _refuse(f"--listen {args.listen}: {err.strerror or err}")
    signal.signal(signal.SIGINT, link.stop)
    signal.signal(signal.SIGTERM, link.stop)
    print(f"quadstack positioning: serving {_vehicles(vehicles)}; units on udp {link.address[0]}:{link.address[1]}; "
          f"calibration {path}", flush=True)
    try:
        link.run()
    finally:
        link.close()
    s = core.stats
    print(f"quadstack positioning: stopped after {link.poses_sent} poses from {s['instants']} instants "
          f"({s['partial_instants']} partial, {s['late_frames']} late frames, {link.bad_datagrams} bad datagrams, "
          f"{s['bad_times']} implausible times, {s['unknown_units']} unknown units, {s['inconsistent']} inconsistent "
          f"poses, {s['rejected_readings']} outlying readings)", flush=True)
    return 0


def _refuse(message: str) -> int:
    """A bad argument or input file: one line on stderr, exit status 2 (argparse's)."""
    print(f"quadstack positioning serve: {message}", file=sys.stderr, flush=True)
    return 2


def _vehicles(vehicles: dict) -> str:
    return f"{len(vehicles)} vehicle(s) ({', '.join(f'{k}: udp {h}:{p}' for k, (h, p) in sorted(vehicles.items()))})"


def _serve_with_workers(args, vehicles: dict, path: Path, gcs: list[str]) -> int:
    """W worker processes (this command, one each), vehicles dealt round-robin, behind a Relay on --listen."""
    host = listen_address(args.listen)[0]
    items = sorted(vehicles.items())
    workers = []
    for j in range(min(args.workers, len(items))):
        cmd = [sys.executable, "-m", "quadstack.cli", "positioning", "serve", "--listen", f"udp:{host}:0",
               "--calibration", str(path), "--method", args.method] + [f"--gcs={g}" for g in gcs]
        cmd += signing_options(args)  # the workers sign as this command would
        cmd += [f"--vehicle={k}=udp:{h}:{p}" for k, (h, p) in items[j::args.workers]]
        workers.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True))
    relay = None
    try:
        ports = []
        for w in workers:
            line = w.stdout.readline()
            found = re.search(r"units on udp [^:]+:(\d+)", line)
            if found is None:
                raise SystemExit(f"quadstack positioning: a worker did not start: {line!r}")
            ports.append(int(found.group(1)))
        relay = Relay(listen_address(args.listen), [(host, port) for port in ports], len(load_calibration(path)))
        signal.signal(signal.SIGINT, relay.stop)
        signal.signal(signal.SIGTERM, relay.stop)
        print(f"quadstack positioning: serving {_vehicles(vehicles)}; units on udp {relay.address[0]}:"
              f"{relay.address[1]}; calibration {path}; {len(workers)} workers", flush=True)
        relay.running = True
        while relay.running and all(w.poll() is None for w in workers):
            relay.step()
    finally:
        for w in workers:
            if w.poll() is None:
                w.terminate()
        outs = [w.communicate(timeout=20)[0] for w in workers]
        if relay is not None:
            relay.close()
    poses = sum(int(m.group(1)) for m in (re.search(r"stopped after (\d+) poses", out) for out in outs) if m)
    print(f"quadstack positioning: stopped after {poses} poses ({len(workers)} workers, "
          f"{relay.bad_datagrams} bad datagrams at the relay)", flush=True)
    return 0 if all(w.returncode == 0 for w in workers) else 1

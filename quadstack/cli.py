"""The `quadstack` command line."""

import argparse
import json
import sys
from pathlib import Path

from flightstack.params import ParamError, ParamRegistry


def _registry(assignments: list[str]) -> ParamRegistry:
    registry = ParamRegistry()
    for text in assignments:
        name, sep, value = text.partition("=")
        if not sep:
            raise SystemExit(f"--param wants NAME=VALUE, got {text!r}")
        try:
            registry.set(name.strip().upper(), float(value))
        except (ParamError, ValueError) as err:
            raise SystemExit(f"--param {text}: {err}")
    return registry


def _fly(args) -> int:
    from quadstack.pentagon import fly_pentagon, metrics

    flight = fly_pentagon(args.seed, _registry(args.param))
    result = metrics(flight)
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    if args.plot:
        from quadstack.plots import write_plots

        paths = write_plots(flight, Path(args.plot))
        print(f"plots: {len(paths)} PNG files in {Path(args.plot).resolve()}", file=sys.stderr)
    return 0 if result["waypoints_reached"] == result["waypoints_total"] and result["landed"] else 1


def _bench(args) -> int:
    if args.target == "gcs":
        from quadstack.bench_gcs import run as bench_gcs

        print(json.dumps(bench_gcs(args.vehicles or 10, args.seconds if args.seconds is not None else 10.0)))
        return 0
    args.seconds = args.seconds if args.seconds is not None else 60.0
    if args.target == "mavlink":
        from quadstack.bench_mavlink import bench_mavlink

        print(json.dumps(bench_mavlink(args.vehicles if args.vehicles else 25, args.seconds)))
        return 0
    from quadstack.bench import bench_sim

    print(json.dumps(bench_sim(args.vehicles or 1, args.seconds, args.seed)))
    return 0


def _sitl(args) -> int:
    from quadstack.sitl import main as sitl_main

    return sitl_main(args)


def param_metadata() -> list[dict]:
    """The registry's metadata as plain data (what ground stations get)."""
    registry = ParamRegistry()
    rows = []
    for name in registry.names():
        p = registry.declaration(name)
        rows.append({"name": p.name, "type": p.kind.__name__, "default": p.default, "min": p.min, "max": p.max,
                     "unit": p.unit, "in_flight": p.in_flight, "description": p.description})
    return rows


def _params(args) -> int:
    print(json.dumps(param_metadata(), indent=1))
    return 0


def _gcs(args) -> int:
    import signal

    from flightstack.mavlink.udp import parse_address
    from groundstation.app import GroundStationApp
    from groundstation.link import GroundLink
    from groundstation.telemetry_log import TelemetryRecorder, default_path

    host, port = parse_address(args.connect.replace("udpin:", "udp:"))
    data_dir = Path(getattr(args, "data_dir", "var"))
    recorder = None if args.no_telemetry_log else TelemetryRecorder(args.telemetry_log or default_path(data_dir),
                                                                     args.connect)
    app = GroundStationApp(GroundLink((host, port), recorder=recorder), param_metadata(), args.host, args.port,
                           data_dir)
    signal.signal(signal.SIGINT, app.stop)
    signal.signal(signal.SIGTERM, app.stop)
    print(f"quadstack gcs: open http://{args.host}:{args.port} (listening for MAVLink on udp {host}:{port})",
          flush=True)
    if recorder is not None:
        print(f"quadstack gcs: telemetry log {recorder.path}", flush=True)
    try:
        app.run()
    finally:
        app.close()
        if recorder is not None:
            recorder.close()
    return 0


def _up(args) -> int:
    """SITL with N vehicles in a subprocess and the ground station here. Ctrl-C (or SIGTERM) stops both;
    if the SITL dies, the ground station stops too."""
    import os
    import signal
    import subprocess
    import threading

    sitl = subprocess.Popen([sys.executable, "-m", "quadstack.cli", "sitl", "--vehicles", str(args.vehicles),
                             "--speed", str(args.speed), "--gcs", f"udp:127.0.0.1:{args.mavlink_port}",
                             "--base-port", str(args.base_port), "--data-dir", args.data_dir])

    stopping = threading.Event()

    def watch() -> None:
        status = sitl.wait()
        if not stopping.is_set():
            print(f"quadstack up: the SITL exited (status {status}); stopping", file=sys.stderr, flush=True)
            os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, daemon=True).start()
    try:
        args.connect = f"udpin:127.0.0.1:{args.mavlink_port}"
        return _gcs(args)
    finally:
        stopping.set()
        if sitl.poll() is None:
            sitl.terminate()
        sitl.wait(timeout=20)
        print("quadstack up: stopped", flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadstack", description="Indoor quadrotor SITL flight stack.")
    sub = parser.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly a mission headless and print its metrics as one JSON line")
    fly.add_argument("mission", choices=["pentagon"])
    fly.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    fly.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")
    fly.add_argument("--plot", metavar="DIR", help="write PNG figures (Figs. 2.10-2.13 and estimates) to DIR")
    fly.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="override a flight-stack parameter (repeatable), e.g. --param BS_POS_A1=1.0")
    fly.set_defaults(run=_fly)

    bench = sub.add_parser("bench", help="benchmarks that print one JSON line")
    bench.add_argument("target", choices=["sim", "mavlink", "gcs"])
    bench.add_argument("--vehicles", type=int, default=0, help="vehicles (default: sim 1, mavlink 25, gcs 10)")
    bench.add_argument("--seconds", type=float, default=None,
                       help="sim: simulated seconds; mavlink: seconds of 100 Hz ATTITUDE (default 60); "
                            "gcs: seconds of pose counting in the browser (default 10)")
    bench.add_argument("--seed", type=int, default=1)
    bench.set_defaults(run=_bench)

    sitl = sub.add_parser("sitl", help="run simulated vehicles that speak MAVLink 2 over UDP")
    sitl.add_argument("--vehicles", type=int, default=1, help="vehicles, system ids 1..N (default 1)")
    sitl.add_argument("--speed", type=float, default=1.0, help="times real time; 0 = as fast as possible")
    sitl.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT",
                      help="where to send (repeatable; default udp:127.0.0.1:14550)")
    sitl.add_argument("--seed", type=int, default=1)
    sitl.add_argument("--base-port", type=int, default=14600, help="vehicle K binds base-port + K (default 14600)")
    sitl.add_argument("--data-dir", default="var", help="parameter files go to DATA_DIR/params (default ./var)")
    sitl.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    sitl.set_defaults(run=_sitl)

    gcs = sub.add_parser("gcs", help="serve the browser ground station (viser)")
    gcs.add_argument("--connect", default="udpin:127.0.0.1:14550", help="where to listen for MAVLink")
    gcs.add_argument("--host", default="127.0.0.1", help="web server address (default: localhost only)")
    gcs.add_argument("--port", type=int, default=8080)
    gcs.add_argument("--telemetry-log", metavar="FILE", default=None,
                     help="record every MAVLink message received to FILE (default var/telemetry/UTC.mcap)")
    gcs.add_argument("--no-telemetry-log", action="store_true", help="record no telemetry log")
    gcs.set_defaults(run=_gcs)

    up = sub.add_parser("up", help="SITL vehicles and the ground station together")
    up.add_argument("--vehicles", type=int, default=1)
    up.add_argument("--speed", type=float, default=1.0)
    up.add_argument("--host", default="127.0.0.1")
    up.add_argument("--port", type=int, default=8080)
    up.add_argument("--mavlink-port", type=int, default=14550, help="the ground station's MAVLink port")
    up.add_argument("--base-port", type=int, default=14600, help="vehicle K binds base-port + K (default 14600)")
    up.add_argument("--data-dir", default="var")
    up.add_argument("--telemetry-log", metavar="FILE", default=None,
                     help="record every MAVLink message received to FILE (default var/telemetry/UTC.mcap)")
    up.add_argument("--no-telemetry-log", action="store_true", help="record no telemetry log")
    up.set_defaults(run=_up)

    params = sub.add_parser("params", help="print the parameter registry's metadata as JSON")
    params.set_defaults(run=_params)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

"""The `quadstack` command line."""

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

from flightstack.params import ParamError, ParamRegistry

# The flight stack's matrices are 3x3 to 9x9: a BLAS worker thread only spins, on the core that the flight
# log's writer (and the other vehicles of a SITL) need. Set before numpy loads; the environment may override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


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

    flight = fly_pentagon(args.seed, _registry(args.param), log=Path(args.log) if args.log else None)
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
    if args.target == "positioning-service":
        from quadstack.bench_positioning_service import run as bench_service

        print(json.dumps(bench_service(args.vehicles or 10, args.seconds if args.seconds is not None else 10.0,
                                       args.workers)))
        return 0
    args.seconds = args.seconds if args.seconds is not None else 60.0
    if args.target == "mavlink":
        from quadstack.bench_mavlink import bench_mavlink

        print(json.dumps(bench_mavlink(args.vehicles if args.vehicles else 25, args.seconds)))
        return 0
    if args.target == "log":
        from quadstack.bench_log import bench_log

        print(json.dumps(bench_log(args.seed)))
        return 0
    if args.target == "signing":
        from quadstack.bench_signing import run as bench_signing

        print(json.dumps(bench_signing()))
        return 0
    if args.target == "replay":
        from quadstack.bench_replay import run as bench_replay

        print(json.dumps(bench_replay(args.minutes, Path(args.log) if args.log else None, args.seed)))
        return 0
    if args.target == "positioning":
        from quadstack.bench_positioning import run as bench_positioning

        print(json.dumps(bench_positioning(args.poses, args.seed, args.noise_px)))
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


def _log(args) -> int:
    from logs import tools
    from logs.reader import FlightLog

    if args.action == "recover":
        from logs.recover import recover

        out = Path(args.out) if args.out else Path(args.file).with_suffix(".recovered.mcap")
        report = recover(Path(args.file), out)
        print(json.dumps({"recovered": str(out), **dataclasses.asdict(report)}))
        return 0
    log = FlightLog(args.file)
    if args.action == "info":
        print(json.dumps(tools.info(log), indent=1))
    elif args.action == "plot":
        paths = tools.plot(log, Path(args.out))
        print(f"{len(paths)} PNG files in {Path(args.out).resolve()}")
    elif args.action == "export":
        def progress(fraction: float) -> None:
            bar = "#" * int(40 * fraction)
            print(f"\rexport [{bar:<40}] {100 * fraction:5.1f} %", end="", file=sys.stderr, flush=True)
        paths = tools.export_csv(log, Path(args.csv), progress)
        print(f"\n{len(paths)} CSV files in {Path(args.csv).resolve()}", file=sys.stderr)
    elif args.action == "params":
        print(json.dumps([d._asdict() for d in tools.param_differences(log.params_final(), _param_values(args.against))],
                         indent=1))
    return 0


def _param_values(source: str) -> dict[str, float]:
    """Parameter values of 'defaults' (the registry), another flight log (.mcap: its final values) or a
    parameter file (QGroundControl, MAVProxy or the SITL's JSON)."""
    if source == "defaults":
        return ParamRegistry().values()
    if source.endswith(".mcap"):
        from logs.reader import FlightLog

        return FlightLog(source).params_final()
    from groundstation.param_file import parse

    return parse(Path(source).read_text())


def _replay(args) -> int:
    import signal

    from groundstation.replay import ReplayApp

    app = ReplayApp(args.files, args.host, args.port)
    signal.signal(signal.SIGINT, app.stop)
    signal.signal(signal.SIGTERM, app.stop)
    print(f"quadstack replay: open http://{args.host}:{args.port}", flush=True)
    try:
        app.run()
    finally:
        app.close()
    return 0


def _positioning_calibrate(args) -> int:
    from positioning.calibration_file import default_path
    from quadstack.positioning_calibrate import run_calibration

    run_calibration(Path(args.out) if args.out else default_path(args.data_dir), seed=args.seed)
    return 0


def _positioning_serve(args) -> int:
    from quadstack.positioning_serve import main as serve_main

    return serve_main(args)


def _params(args) -> int:
    print(json.dumps(param_metadata(), indent=1))
    return 0


def _gcs(args) -> int:
    import signal

    from flightstack.mavlink.udp import parse_address
    from groundstation.app import GroundStationApp
    from groundstation.link import GroundLink
    from groundstation.telemetry_log import TelemetryRecorder, default_path
    from quadstack.signing_setup import key_from

    host, port = parse_address(args.connect.replace("udpin:", "udp:"))
    signing_key = key_from(getattr(args, "signing_passphrase", None), getattr(args, "signing_key", None))
    data_dir = Path(getattr(args, "data_dir", "var"))
    recorder = None if args.no_telemetry_log else TelemetryRecorder(args.telemetry_log or default_path(data_dir),
                                                                     args.connect)
    app = GroundStationApp(GroundLink((host, port), recorder=recorder, signing_key=signing_key), param_metadata(),
                           args.host, args.port, data_dir)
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


def _signing(args) -> int:
    from flightstack.mavlink.udp import parse_address
    from quadstack.signing_setup import SigningSetupError, key_from, set_up

    key = key_from(args.passphrase, args.key_file) if args.action == "setup" else None
    if args.action == "setup" and key is None:
        print("quadstack signing setup: give --passphrase or --key-file", file=sys.stderr)
        return 2
    current = key_from(args.current_passphrase, args.current_key_file)
    try:
        print(f"quadstack signing: {set_up(parse_address(args.vehicle), key, current, args.timeout)}", flush=True)
    except SigningSetupError as err:
        print(f"quadstack signing: {err}", file=sys.stderr)
        return 1
    return 0


def _up(args) -> int:
    """The positioning service and the SITL with N vehicles in subprocesses, the ground station here. Ctrl-C
    (or SIGTERM) stops all three; if the SITL or the service dies, the ground station stops too."""
    import os
    import signal
    import subprocess
    import threading

    from quadstack.signing_setup import signing_options

    units, mavlink = f"udp:127.0.0.1:{args.positioning_port}", f"udp:127.0.0.1:{args.mavlink_port}"
    service = subprocess.Popen([sys.executable, "-m", "quadstack.cli", "positioning", "serve", "--listen", units,
                                "--gcs", mavlink, "--data-dir", args.data_dir]
                               + [f"--vehicle={k}=udp:127.0.0.1:{args.base_port + k}" for k in range(1, args.vehicles + 1)]
                               + signing_options(args))
    sitl = subprocess.Popen([sys.executable, "-m", "quadstack.cli", "sitl", "--vehicles", str(args.vehicles),
                             "--speed", str(args.speed), "--gcs", mavlink, "--base-port", str(args.base_port),
                             "--data-dir", args.data_dir, "--positioning", units])
    children = {"the SITL": sitl, "the positioning service": service}
    stopping = threading.Event()

    def watch(name: str, proc: subprocess.Popen) -> None:
        status = proc.wait()
        if not stopping.is_set():
            print(f"quadstack up: {name} exited (status {status}); stopping", file=sys.stderr, flush=True)
            os.kill(os.getpid(), signal.SIGTERM)
    for name, proc in children.items():
        threading.Thread(target=watch, args=(name, proc), daemon=True).start()
    try:
        args.connect = f"udpin:127.0.0.1:{args.mavlink_port}"
        return _gcs(args)
    finally:
        stopping.set()
        for proc in children.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in children.values():
            proc.wait(timeout=20)
        print("quadstack up: stopped", flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadstack", description="Indoor quadrotor SITL flight stack.")
    sub = parser.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly a mission headless and print its metrics as one JSON line")
    fly.add_argument("mission", choices=["pentagon"])
    fly.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    fly.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")
    fly.add_argument("--plot", metavar="DIR", help="write PNG figures (Figs. 2.10-2.13 and estimates) to DIR")
    fly.add_argument("--log", metavar="FILE", help="write the on-board flight log (MCAP, logs/topics.py) to FILE")
    fly.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="override a flight-stack parameter (repeatable), e.g. --param BS_POS_A1=1.0")
    fly.set_defaults(run=_fly)

    bench = sub.add_parser("bench", help="benchmarks that print one JSON line")
    bench.add_argument("target", choices=["sim", "mavlink", "gcs", "log", "replay", "positioning",
                                          "positioning-service", "signing"])
    bench.add_argument("--vehicles", type=int, default=0, help="vehicles (default: sim 1, mavlink 25, gcs 10)")
    bench.add_argument("--seconds", type=float, default=None,
                       help="sim: simulated seconds; mavlink: seconds of 100 Hz ATTITUDE (default 60); "
                            "gcs: seconds of pose counting in the browser (default 10)")
    bench.add_argument("--minutes", type=float, default=10.0, help="replay: minutes of flight log (default 10)")
    bench.add_argument("--workers", type=int, default=1, help="positioning-service: the service's --workers (default 1)")
    bench.add_argument("--log", metavar="FILE", help="replay: a flight log to seek in instead of a new one")
    bench.add_argument("--poses", type=int, default=2000, help="positioning: random poses (default 2000)")
    bench.add_argument("--noise-px", type=float, default=None,
                       help="positioning: window-edge jitter, px for a 10 px window (default: the units' 0.4)")
    bench.add_argument("--seed", type=int, default=1, help="sim, log: seed of the flight (default 1)")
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
    sitl.add_argument("--log-dir", default=None, metavar="DIR",
                      help="write one MCAP flight log per flight (arm to disarm) to DIR/vehicle-K/")
    sitl.add_argument("--positioning", default=None, metavar="udp:HOST:PORT",
                      help="simulate the sensor units and send their readings to the positioning service there; "
                           "the vehicles fuse its poses (POS_SOURCE = 1)")
    sitl.set_defaults(run=_sitl)

    gcs = sub.add_parser("gcs", help="serve the browser ground station (viser)")
    gcs.add_argument("--connect", default="udpin:127.0.0.1:14550", help="where to listen for MAVLink")
    gcs.add_argument("--host", default="127.0.0.1", help="web server address (default: localhost only)")
    gcs.add_argument("--port", type=int, default=8080)
    gcs.add_argument("--telemetry-log", metavar="FILE", default=None,
                     help="record every MAVLink message received to FILE (default var/telemetry/UTC.mcap)")
    gcs.add_argument("--no-telemetry-log", action="store_true", help="record no telemetry log")
    gcs.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                     help="sign every message sent with SHA-256(TEXT), MAVProxy's key of `signing key TEXT`")
    gcs.add_argument("--signing-key", metavar="FILE", default=None,
                     help="the same, the passphrase being FILE's first line (keeps it off the command line)")
    gcs.set_defaults(run=_gcs)

    signing = sub.add_parser("signing", help="MAVLink 2 signing: give a vehicle a key (SETUP_SIGNING) or turn it off")
    signing.add_argument("action", choices=["setup", "off"])
    signing.add_argument("--vehicle", required=True, metavar="udp:HOST:PORT", help="the vehicle's UDP address")
    signing.add_argument("--passphrase", metavar="TEXT", help="setup: the new key is SHA-256(TEXT), as MAVProxy's")
    signing.add_argument("--key-file", metavar="FILE", help="setup: the passphrase is FILE's first line")
    signing.add_argument("--current-passphrase", metavar="TEXT",
                         help="the vehicle's current passphrase, when it signs already (required then)")
    signing.add_argument("--current-key-file", metavar="FILE", help="the same, from FILE's first line")
    signing.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle (default 10)")
    signing.set_defaults(run=_signing)

    up = sub.add_parser("up", help="SITL vehicles and the ground station together")
    up.add_argument("--vehicles", type=int, default=1)
    up.add_argument("--speed", type=float, default=1.0)
    up.add_argument("--host", default="127.0.0.1")
    up.add_argument("--port", type=int, default=8080)
    up.add_argument("--mavlink-port", type=int, default=14550, help="the ground station's MAVLink port")
    up.add_argument("--base-port", type=int, default=14600, help="vehicle K binds base-port + K (default 14600)")
    up.add_argument("--positioning-port", type=int, default=14590,
                    help="where the positioning service hears the sensor units (default 14590)")
    up.add_argument("--data-dir", default="var")
    up.add_argument("--telemetry-log", metavar="FILE", default=None,
                     help="record every MAVLink message received to FILE (default var/telemetry/UTC.mcap)")
    up.add_argument("--no-telemetry-log", action="store_true", help="record no telemetry log")
    up.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                    help="the ground station and the positioning service sign with SHA-256(TEXT)")
    up.add_argument("--signing-key", metavar="FILE", default=None, help="the same, the passphrase on FILE's first line")
    up.set_defaults(run=_up)

    params = sub.add_parser("params", help="print the parameter registry's metadata as JSON")
    params.set_defaults(run=_params)

    log = sub.add_parser("log", help="inspect, plot, export, compare and recover on-board flight logs (MCAP)")
    log_sub = log.add_subparsers(dest="action", required=True)
    info = log_sub.add_parser("info", help="duration, topics, counts and rates, parameters, the flight's summary")
    info.add_argument("file")
    plot = log_sub.add_parser("plot", help="the thesis-style figures as PNG")
    plot.add_argument("file")
    plot.add_argument("--out", required=True, metavar="DIR")
    export = log_sub.add_parser("export", help="one CSV per topic")
    export.add_argument("file")
    export.add_argument("--csv", required=True, metavar="DIR")
    lparams = log_sub.add_parser("params", help="the parameters that differ from another log, a parameter file "
                                                "or the defaults")
    lparams.add_argument("file")
    lparams.add_argument("--against", default="defaults", metavar="FILE_OR_DEFAULTS")
    recover = log_sub.add_parser("recover", help="rewrite a complete, indexed file from a truncated one")
    recover.add_argument("file")
    recover.add_argument("--out", metavar="FILE", help="default FILE.recovered.mcap")
    log.set_defaults(run=_log)

    replay = sub.add_parser("replay", help="the ground station's 3D view driven by flight logs (a second log "
                                           "is overlaid)")
    replay.add_argument("files", nargs="+", metavar="FILE")
    replay.add_argument("--host", default="127.0.0.1")
    replay.add_argument("--port", type=int, default=8080)
    replay.set_defaults(run=_replay)

    positioning = sub.add_parser("positioning", help="the indoor positioning system (chapter 3)")
    positioning_sub = positioning.add_subparsers(dest="action", required=True)
    calibrate = positioning_sub.add_parser(
        "calibrate", help="simulate the calibration procedure of 3.4 in the default room, print Table 3.2 per "
                          "unit and write the calibration file")
    calibrate.add_argument("--out", metavar="FILE", help="calibration file (default DATA_DIR/positioning/calibration.json)")
    calibrate.add_argument("--data-dir", default="var", help="data directory (default ./var)")
    calibrate.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    calibrate.set_defaults(run=_positioning_calibrate)
    serve = positioning_sub.add_parser("serve", help="the positioning service: the units' readings in, each vehicle's "
                                                     "pose out (VISION_POSITION_ESTIMATE) at the units' 50 Hz")
    serve.add_argument("--listen", default="udp:127.0.0.1:14590", metavar="udp:HOST:PORT",
                       help="where the units' readings arrive (default udp:127.0.0.1:14590)")
    serve.add_argument("--vehicle", action="append", default=[], metavar="K=udp:HOST:PORT",
                       help="vehicle K's MAVLink address (repeatable; default 1=udp:127.0.0.1:14601)")
    serve.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT",
                       help="where the service's health goes (repeatable; default udp:127.0.0.1:14550)")
    serve.add_argument("--calibration", metavar="FILE", help="calibration file (default DATA_DIR/positioning/"
                                                            "calibration.json; simulated and written if missing)")
    serve.add_argument("--data-dir", default="var", help="data directory (default ./var)")
    serve.add_argument("--method", choices=["penalty", "constrained"], default="penalty",
                       help="structure reconstruction of 3.5.2 (default penalty)")
    serve.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                       help="sign the poses with SHA-256(TEXT), the vehicles' MAVLink 2 key (quadstack signing setup)")
    serve.add_argument("--signing-key", metavar="FILE", default=None, help="the same, the passphrase on FILE's first line")
    serve.add_argument("--workers", type=int, default=1,
                       help="worker processes sharing the vehicles behind one listening address (default 1)")
    serve.set_defaults(run=_positioning_serve)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

"""The `quadstack` command line."""

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from flightstack.params import ParamError, ParamRegistry
from quadstack import formation_fly, formation_run
from quadstack.addresses import LISTEN, listen_address, send_address, vehicle_address
from quadstack.addresses import parse as parse_address

# The flight stack's matrices are 3x3 to 9x9: a BLAS worker thread only spins, on the core that the flight
# log's writer (and the other vehicles of a SITL) need. Set before numpy loads; the environment may override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


class _Parser(argparse.ArgumentParser):
    """argparse, its errors in one line: 'quadstack sitl: error: argument --gcs: ...', exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _refuse(command: str, message: str) -> int:
    """A bad argument or input file found after parsing: one line on stderr, exit status 2 (argparse's)."""
    print(f"quadstack {command}: {message}", file=sys.stderr, flush=True)
    return 2


def _checked(parse):
    """An argparse type: the argument's text, once `parse` (e.g. a quadstack.addresses parser) accepts it."""
    def check(text: str) -> str:
        try:
            parse(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        return text
    return check


def _port(text: str) -> int:
    """An argparse type: a TCP or UDP port, 0..65535 (0: any free one)."""
    if not (text.isascii() and text.isdigit()) or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number 0..65535")
    return int(text)


def _set_param(registry: ParamRegistry, text: str) -> None:
    """Apply one --param NAME=VALUE; ValueError (one line) if it is malformed or the registry refuses it."""
    name, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"wants NAME=VALUE, got {text!r}")
    try:
        registry.set(name.strip().upper(), float(value))
    except (ParamError, ValueError) as err:
        raise ValueError(f"{text}: {err}") from None


def _registry(assignments: list[str]) -> ParamRegistry:
    registry = ParamRegistry()
    for text in assignments:
        _set_param(registry, text)
    return registry


def _fly(args) -> int:
    if args.mission == "formation":
        return formation_fly.run(args)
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


def _vehicle_counts(text: str) -> int | tuple[int, ...]:
    """--vehicles: one count, or several separated by commas (bench formation)."""
    counts = tuple(int(part) for part in text.split(","))
    return counts[0] if len(counts) == 1 else counts


def _formation_plan(args) -> int:
    from quadstack.formation_plan import run

    return run(args)


def _bench(args) -> int:
    if args.target == "formation":
        from quadstack.bench_formation import bench_size

        for vehicles in args.vehicles if isinstance(args.vehicles, tuple) else (args.vehicles or 25,):
            print(json.dumps(bench_size(vehicles)), flush=True)
        return 0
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
    """Exit status: 0 done; 1 done with what a damaged file let be read (one line on stderr says what was
    skipped); 2 a file that cannot be read (one line)."""
    from logs.reader import LogError

    command = f"log {args.action}"
    try:
        damage = _log_action(args)
    except LogError as err:
        return _refuse(command, str(err))
    except OSError as err:
        return _refuse(command, f"{err.filename or ''}: {err.strerror or err}")
    if damage is not None:
        print(f"quadstack {command}: {damage}", file=sys.stderr, flush=True)
        return 1
    return 0


def _log_action(args) -> str | None:
    """Run the log tool; the damage of a file it read in part (the log's or --against's, one line) or None."""
    from logs import tools
    from logs.reader import FlightLog, LogError

    if args.action == "recover":
        from logs.recover import recover

        out = Path(args.out) if args.out else Path(args.file).with_suffix(".recovered.mcap")
        try:
            report = recover(Path(args.file), out)
        except ValueError as err:  # not MCAP, nothing to salvage, or the input as its own output
            raise LogError(str(err)) from None
        print(json.dumps({"recovered": str(out), **dataclasses.asdict(report)}))
        return None
    log = FlightLog(args.file)
    other = None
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
        values, other = _param_values(args.against)
        print(json.dumps([d._asdict() for d in tools.param_differences(log.params_final(), values)], indent=1))
    return log.damage or (other.damage if other is not None else None)


def _param_values(source: str):
    """(parameter values, the FlightLog they come from or None) of 'defaults' (the registry), another flight log
    (.mcap: its final values) or a parameter file (QGroundControl, MAVProxy or the SITL's JSON); LogError if
    it cannot be read."""
    from logs.reader import FlightLog, LogError

    if source == "defaults":
        return ParamRegistry().values(), None
    if source.endswith(".mcap"):
        log = FlightLog(source)
        return log.params_final(), log
    from groundstation.param_file import parse

    try:
        return parse(Path(source).read_text()), None
    except OSError as err:
        raise LogError(f"--against {source}: {err.strerror or err}") from None
    except (UnicodeDecodeError, ValueError) as err:
        raise LogError(f"--against {source}: not a parameter file ({err})") from None


def _replay(args) -> int:
    import signal

    from groundstation.replay import ReplayApp
    from logs.reader import LogError

    try:
        app = ReplayApp(args.files, args.host, args.port)
    except LogError as err:
        return _refuse("replay", str(err))
    signal.signal(signal.SIGINT, app.stop)
    signal.signal(signal.SIGTERM, app.stop)
    for damage in app.damage:
        print(f"quadstack replay: {damage}", file=sys.stderr, flush=True)
    print(f"quadstack replay: open {app.url}", flush=True)
    try:
        app.run()
    finally:
        app.close()
    return 1 if app.damage else 0


def _positioning_calibrate(args) -> int:
    from positioning.calibration_file import default_path
    from quadstack.positioning_calibrate import run_calibration

    path = Path(args.out) if args.out else default_path(args.data_dir)
    try:
        run_calibration(path, seed=args.seed)
    except OSError as err:
        return _refuse("positioning calibrate", f"{path}: {err.strerror or err}")
    return 0


def _positioning_serve(args) -> int:
    from quadstack.positioning_serve import main as serve_main

    return serve_main(args)


def _params(args) -> int:
    print(json.dumps(param_metadata(), indent=1))
    return 0


def _gcs(args) -> int:
    import ipaddress
    import signal
    import socket

    from groundstation.app import GroundStationApp
    from groundstation.link import GroundLink
    from groundstation.telemetry_log import TelemetryRecorder, default_path
    from quadstack.signing_setup import key_from

    command = args.command
    address = parse_address(args.connect)
    signing_key = key_from(getattr(args, "signing_passphrase", None), getattr(args, "signing_key", None))
    try:
        web = socket.create_server((args.host, 0))  # the web server's address exists here (viser would retry)
        web.close()
        if address.direction == LISTEN:
            link = GroundLink(address.endpoint, signing_key=signing_key)
            where = f"listening for MAVLink on udp {link.address[0]}:{link.address[1]}"
        else:
            target = (socket.gethostbyname(address.host), address.port)
            loopback = ipaddress.ip_address(target[0]).is_loopback
            link = GroundLink(("127.0.0.1" if loopback else "0.0.0.0", 0), target=target,  # answers come here
                              signing_key=signing_key)
            where = f"sending MAVLink to udp {target[0]}:{target[1]} from udp {link.address[0]}:{link.address[1]}"
    except OSError as err:
        return _refuse(command, f"--connect {args.connect}, --host {args.host}: {err.strerror or err}")
    data_dir = Path(getattr(args, "data_dir", "var"))
    try:
        recorder = None if args.no_telemetry_log else TelemetryRecorder(args.telemetry_log or default_path(data_dir),
                                                                         args.connect)
    except OSError as err:
        link.close()
        return _refuse(command, f"telemetry log: {err.strerror or err}: {err.filename or ''}")
    link.recorder = recorder
    app = GroundStationApp(link, param_metadata(), args.host, args.port, data_dir)
    signal.signal(signal.SIGINT, app.stop)
    signal.signal(signal.SIGTERM, app.stop)
    print(f"quadstack gcs: open {app.url} ({where})", flush=True)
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
    from quadstack.signing_setup import SigningSetupError, key_from, set_up

    key = key_from(args.passphrase, args.key_file) if args.action == "setup" else None
    if args.action == "setup" and key is None:
        print("quadstack signing setup: give --passphrase or --key-file", file=sys.stderr)
        return 2
    current = key_from(args.current_passphrase, args.current_key_file)
    try:
        print(f"quadstack signing: {set_up(send_address(args.vehicle), key, current, args.timeout)}", flush=True)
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


def _fuzz(args) -> int:
    from quadstack.fuzz import run

    start = time.perf_counter()
    if args.udp:
        from quadstack.fuzz.udp import loopback_address

        try:
            address = loopback_address(args.udp)
        except ValueError as err:
            raise SystemExit(f"--udp {args.udp}: {err}")
        try:
            udp = run.fuzz_udp(address, args.datagrams, args.seconds, args.seed, args.system_id, args.rate)
        except RuntimeError as err:
            raise SystemExit(f"quadstack fuzz --udp: {err}")
        result = run.summary(args.seed, {"udp": udp}, time.perf_counter() - start)
    else:
        result = run.run(args.target, args.datagrams, args.seed, args.hang)
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    return 0 if result["ok"] else 1


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadstack", description="Indoor quadrotor SITL flight stack.")
    sub = parser.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly a mission headless and print its metrics as one JSON line")
    fly.add_argument("mission", choices=["pentagon", "formation"])
    fly.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    fly.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")
    fly.add_argument("--plot", metavar="DIR", help="write PNG figures (Figs. 2.10-2.13 and estimates) to DIR")
    fly.add_argument("--log", metavar="FILE", help="write the on-board flight log (MCAP, logs/topics.py) to FILE")
    fly.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     type=_checked(lambda text: _set_param(ParamRegistry(), text)),
                     help="override a flight-stack parameter (repeatable), e.g. --param BS_POS_A1=1.0")
    fly.set_defaults(run=_fly)
    formation_fly.add_arguments(fly)

    bench = sub.add_parser("bench", help="benchmarks that print one JSON line")
    bench.add_argument("target", choices=["sim", "mavlink", "gcs", "log", "replay", "positioning",
                                          "positioning-service", "formation", "signing"])
    bench.add_argument("--vehicles", type=_vehicle_counts, default=0,
                       help="vehicles (default: sim 1, mavlink 25, gcs 10; formation: a list, e.g. 25,50,100)")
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
    sitl.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT", type=_checked(send_address),
                      help="where to send (repeatable; default udp:127.0.0.1:14550)")
    sitl.add_argument("--seed", type=int, default=1)
    sitl.add_argument("--base-port", type=_port, default=14600, help="vehicle K binds base-port + K (default 14600)")
    sitl.add_argument("--data-dir", default="var", help="parameter files go to DATA_DIR/params (default ./var)")
    sitl.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    sitl.add_argument("--log-dir", default=None, metavar="DIR",
                      help="write one MCAP flight log per flight (arm to disarm) to DIR/vehicle-K/")
    sitl.add_argument("--positioning", default=None, metavar="udp:HOST:PORT", type=_checked(send_address),
                      help="simulate the sensor units and send their readings to the positioning service there; "
                           "the vehicles fuse its poses (POS_SOURCE = 1)")
    sitl.set_defaults(run=_sitl)

    gcs = sub.add_parser("gcs", help="serve the browser ground station (viser)")
    gcs.add_argument("--connect", default="udpin:127.0.0.1:14550", type=_checked(parse_address),
                     help="udpin:HOST:PORT listens for MAVLink there (default udpin:127.0.0.1:14550); "
                          "udpout:HOST:PORT or udp:HOST:PORT sends to a vehicle there")
    gcs.add_argument("--host", default="127.0.0.1", help="web server address (default: localhost only)")
    gcs.add_argument("--port", type=_port, default=8080, help="web server port (default 8080; the next free one "
                                                              "if taken)")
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
    signing.add_argument("--vehicle", required=True, metavar="udp:HOST:PORT", type=_checked(send_address), help="the vehicle's UDP address")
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
    up.add_argument("--port", type=_port, default=8080)
    up.add_argument("--mavlink-port", type=_port, default=14550, help="the ground station's MAVLink port")
    up.add_argument("--base-port", type=_port, default=14600, help="vehicle K binds base-port + K (default 14600)")
    up.add_argument("--positioning-port", type=_port, default=14590,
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
    replay.add_argument("--port", type=_port, default=8080)
    replay.set_defaults(run=_replay)

    formation = sub.add_parser("formation", help="formation change planning (chapter 4.4-4.6)")
    formation_sub = formation.add_subparsers(dest="action", required=True)
    fplan = formation_sub.add_parser("plan", help="plan a formation change, validate it, print one JSON line")
    source = fplan.add_mutually_exclusive_group(required=True)
    source.add_argument("--vehicles", type=int, help="vehicles of a seeded instance (4.6.1; with --malfunctioning 4.6.2)")
    source.add_argument("--instance", metavar="FILE", help="an instance file (JSON, see formation/instance.py)")
    fplan.add_argument("--seed", type=int, default=0, help="seed of the instance (default 0)")
    fplan.add_argument("--malfunctioning", type=int, default=0, help="malfunctioning vehicles (default 0)")
    fplan.add_argument("--planner", choices=["thesis", "capt"], default="thesis")
    fplan.add_argument("--json", metavar="FILE", help="write the plan (steps, every vehicle's (t, x, y, z) path)")
    fplan.add_argument("--plot", metavar="DIR", help="write Figs. 4.14-4.19 as PNG files to DIR")
    fplan.add_argument("--routes-per-start", type=int, default=5, help="preselected routes per start (default 5)")
    fplan.add_argument("--node-budget", type=int, default=5000, help="clique search nodes per step (default 5000)")
    fplan.add_argument("--clique-total", type=float, metavar="S", help="clique time limit after the first candidate")
    fplan.add_argument("--clique-idle", type=float, metavar="S", help="clique time limit without a better candidate")
    fplan.add_argument("--virtual-radius", type=float, default=2.0,
                       help="virtual-target sphere radius around fixed points, in ds (default 2, as 4.6.2)")
    fplan.add_argument("--no-virtual-targets", action="store_true", help="plan without virtual targets")
    fplan.set_defaults(run=_formation_plan)
    frun = formation_sub.add_parser("run", help="fly a formation plan over MAVLink (OFFBOARD on simulated time), "
                                                "HOLD all when two estimates come too close; one JSON line")
    formation_run.add_arguments(frun)
    frun.set_defaults(run=formation_run.run)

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
                       type=_checked(listen_address),
                       help="where the units' readings arrive (default udp:127.0.0.1:14590)")
    serve.add_argument("--vehicle", action="append", default=[], metavar="K=udp:HOST:PORT",
                       type=_checked(vehicle_address),
                       help="vehicle K's MAVLink address (repeatable; default 1=udp:127.0.0.1:14601)")
    serve.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT", type=_checked(send_address),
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

    fuzz = sub.add_parser("fuzz", help="feed hostile datagrams to the vehicle and the positioning service, check "
                                       "their invariants and print one JSON line (exit 1 on any violation)")
    fuzz.add_argument("--target", choices=["vehicle", "positioning", "both"], default="both",
                      help="what to fuzz in process (default both)")
    fuzz.add_argument("--datagrams", type=int, default=100_000, help="datagrams per target (default 100000)")
    fuzz.add_argument("--seed", type=int, default=1, help="seed of the datagrams (default 1)")
    fuzz.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")
    fuzz.add_argument("--hang", type=float, default=1.0, metavar="S",
                      help="wall seconds after which one input or step counts as a hang (default 1)")
    fuzz.add_argument("--udp", metavar="HOST:PORT", help="fuzz a running vehicle over UDP instead (loopback only)")
    fuzz.add_argument("--seconds", type=float, default=60.0, help="with --udp: at most this long (default 60)")
    fuzz.add_argument("--rate", type=float, default=1000.0, help="with --udp: datagrams per second (default 1000)")
    fuzz.add_argument("--system-id", type=int, default=1, help="with --udp: the vehicle's system id (default 1)")
    fuzz.set_defaults(run=_fuzz)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

"""`quadstack log info|plot|export|params|recover`: the on-board flight log's tools (logs/tools.py)."""

import dataclasses
import json
import sys
from pathlib import Path

from flightstack.params import ParamRegistry
from quadstack.commands.arguments import refuse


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


def add_arguments(parser) -> None:
    log_sub = parser.add_subparsers(dest="action", required=True)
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


def run(args) -> int:
    """Exit status: 0 done; 1 done with what a damaged file let be read (one line on stderr says what was
    skipped); 2 a file that cannot be read (one line)."""
    from logs.reader import LogError

    command = f"log {args.action}"
    try:
        damage = _log_action(args)
    except LogError as err:
        return refuse(command, str(err))
    except OSError as err:
        return refuse(command, f"{err.filename or ''}: {err.strerror or err}")
    if damage is not None:
        print(f"quadstack {command}: {damage}", file=sys.stderr, flush=True)
        return 1
    return 0

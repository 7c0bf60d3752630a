"""`quadstack positioning calibrate|serve`: the indoor positioning system of chapter 3."""

from pathlib import Path

from quadstack.addresses import listen_address, send_address, vehicle_address
from quadstack.commands.arguments import checked, refuse


def _calibrate(args) -> int:
    from positioning.calibration_file import default_path
    from quadstack.positioning_calibrate import run_calibration

    path = Path(args.out) if args.out else default_path(args.data_dir)
    try:
        run_calibration(path, seed=args.seed)
    except OSError as err:
        return refuse("positioning calibrate", f"{path}: {err.strerror or err}")
    return 0


def _serve(args) -> int:
    from quadstack.positioning_serve import main as serve_main

    return serve_main(args)


def add_arguments(parser) -> None:
    positioning_sub = parser.add_subparsers(dest="action", required=True)
    calibrate = positioning_sub.add_parser(
        "calibrate", help="simulate the calibration procedure of 3.4 in the default room, print Table 3.2 per "
                          "unit and write the calibration file")
    calibrate.add_argument("--out", metavar="FILE", help="calibration file (default DATA_DIR/positioning/calibration.json)")
    calibrate.add_argument("--data-dir", default="var", help="data directory (default ./var)")
    calibrate.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    calibrate.set_defaults(run=_calibrate)
    serve = positioning_sub.add_parser("serve", help="the positioning service: the units' readings in, each vehicle's "
                                                     "pose out (VISION_POSITION_ESTIMATE) at the units' 50 Hz")
    serve.add_argument("--listen", default="udp:127.0.0.1:14590", metavar="udp:HOST:PORT",
                       type=checked(listen_address),
                       help="where the units' readings arrive (default udp:127.0.0.1:14590)")
    serve.add_argument("--vehicle", action="append", default=[], metavar="K=udp:HOST:PORT",
                       type=checked(vehicle_address),
                       help="vehicle K's MAVLink address (repeatable; default 1=udp:127.0.0.1:14601)")
    serve.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT", type=checked(send_address),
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
    serve.set_defaults(run=_serve)

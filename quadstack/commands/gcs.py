"""`quadstack gcs`: the browser ground station (viser) for any MAVLink vehicle."""

from pathlib import Path

from flightstack.params import ParamRegistry
from quadstack.addresses import LISTEN
from quadstack.addresses import parse as parse_address
from quadstack.commands.arguments import checked, port, refuse


def add_arguments(parser) -> None:
    parser.add_argument("--connect", default="udpin:127.0.0.1:14550", type=checked(parse_address),
                        help="udpin:HOST:PORT listens for MAVLink there (default udpin:127.0.0.1:14550); "
                             "udpout:HOST:PORT or udp:HOST:PORT sends to a vehicle there")
    parser.add_argument("--host", default="127.0.0.1", help="web server address (default: localhost only)")
    parser.add_argument("--port", type=port, default=8080, help="web server port (default 8080; the next free one "
                                                                 "if taken)")
    parser.add_argument("--telemetry-log", metavar="FILE", default=None,
                        help="record every MAVLink message received to FILE (default var/telemetry/UTC.mcap)")
    parser.add_argument("--no-telemetry-log", action="store_true", help="record no telemetry log")
    parser.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                        help="sign every message sent with SHA-256(TEXT), MAVProxy's key of `signing key TEXT`")
    parser.add_argument("--signing-key", metavar="FILE", default=None,
                        help="the same, the passphrase being FILE's first line (keeps it off the command line)")


def run(args) -> int:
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
        return refuse(command, f"--connect {args.connect}, --host {args.host}: {err.strerror or err}")
    data_dir = Path(getattr(args, "data_dir", "var"))
    try:
        recorder = None if args.no_telemetry_log else TelemetryRecorder(args.telemetry_log or default_path(data_dir),
                                                                         args.connect)
    except OSError as err:
        link.close()
        return refuse(command, f"telemetry log: {err.strerror or err}: {err.filename or ''}")
    link.recorder = recorder
    app = GroundStationApp(link, ParamRegistry().metadata(), args.host, args.port, data_dir)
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

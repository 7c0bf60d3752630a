"""`quadstack replay FILE [FILE2]`: the ground station's 3D view driven by flight logs."""

import sys

from quadstack.commands.arguments import port, refuse


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=port, default=8080)


def run(args) -> int:
    import signal

    from groundstation.replay import ReplayApp
    from logs.reader import LogError

    try:
        app = ReplayApp(args.files, args.host, args.port)
    except LogError as err:
        return refuse("replay", str(err))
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

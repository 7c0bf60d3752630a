"""`quadstack up`: the positioning service and the SITL in subprocesses, the ground station in this one."""

import sys

from quadstack.commands import gcs
from quadstack.commands.arguments import port, refuse


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=int, default=1)
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=port, default=8080)
    parser.add_argument("--mavlink-port", type=port, default=14550, help="the ground station's MAVLink port")
    parser.add_argument("--base-port", type=port, default=14600, help="vehicle K binds base-port + K (default 14600)")
    parser.add_argument("--positioning-port", type=port, default=14590,
                        help="where the positioning service hears the sensor units (default 14590)")
    parser.add_argument("--data-dir", default="var")
    parser.add_argument("--telemetry-log", metavar="FILE", default=None,
                        help="record every MAVLink message received to FILE (default var/telemetry/UTC.mcap)")
    parser.add_argument("--no-telemetry-log", action="store_true", help="record no telemetry log")
    parser.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                        help="the ground station and the positioning service sign with SHA-256(TEXT)")
    parser.add_argument("--signing-key", metavar="FILE", default=None, help="the same, the passphrase on FILE's first line")


def run(args) -> int:
    """The positioning service and the SITL with N vehicles in subprocesses, the ground station here. Ctrl-C
    (or SIGTERM) stops all three; if the SITL or the service exits (its reason on stderr), the other one and
    the ground station stop too, and the exit status is 1 if it failed."""
    import os
    import signal
    import subprocess
    import threading

    from quadstack.signing_setup import signing_options

    for option, number in (("--mavlink-port", args.mavlink_port), ("--positioning-port", args.positioning_port)):
        if number == 0:
            return refuse("up", f"{option} 0: the SITL and the positioning service send there, give a port")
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
    first_exit = threading.Lock()  # held by the watcher of the child that exits first: the others' exits follow
    failed: list[str] = []

    def watch(name: str, proc: subprocess.Popen) -> None:
        status = proc.wait()
        if stopping.is_set() or not first_exit.acquire(blocking=False):
            return
        print(f"quadstack up: {name} exited (status {status}); stopping", file=sys.stderr, flush=True)
        if status != 0:  # not a Ctrl-C, which stops every child with status 0
            failed.append(name)
            for other in children.values():  # now: a SIGTERM before the ground station handles it ends this process
                if other.poll() is None:
                    other.terminate()
        while not stopping.is_set():  # again each second until it stops: one between handler and loop is lost
            os.kill(os.getpid(), signal.SIGTERM)
            stopping.wait(1.0)
    for name, proc in children.items():
        threading.Thread(target=watch, args=(name, proc), daemon=True).start()
    try:
        args.connect = f"udpin:127.0.0.1:{args.mavlink_port}"
        status = gcs.run(args)
        return 1 if failed and status == 0 else status
    finally:
        stopping.set()
        for proc in children.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in children.values():
            proc.wait(timeout=20)
        print("quadstack up: stopped", flush=True)

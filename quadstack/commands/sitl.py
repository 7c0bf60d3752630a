"""`quadstack sitl`: simulated vehicles that speak MAVLink 2 over UDP (quadstack/sitl.py)."""

from quadstack.addresses import send_address
from quadstack.commands.arguments import add_gust_arguments, checked, port


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=int, default=1, help="vehicles, system ids 1..N (default 1)")
    parser.add_argument("--speed", type=float, default=1.0, help="times real time; 0 = as fast as possible")
    parser.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT", type=checked(send_address),
                        help="where to send (repeatable; default udp:127.0.0.1:14550)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--base-port", type=port, default=14600, help="vehicle K binds base-port + K (default 14600)")
    parser.add_argument("--data-dir", default="var", help="parameter files go to DATA_DIR/params (default ./var)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    parser.add_argument("--log-dir", default=None, metavar="DIR",
                        help="write one MCAP flight log per flight (arm to disarm) to DIR/vehicle-K/")
    parser.add_argument("--positioning", default=None, metavar="udp:HOST:PORT", type=checked(send_address),
                        help="simulate the sensor units and send their readings to the positioning service there; "
                             "the vehicles fuse its poses (POS_SOURCE = 1)")
    add_gust_arguments(parser, "every vehicle (K: gusts of [seed, K]): ")
    parser.add_argument("--truth", default=None, metavar="FILE",
                        help="write the vehicles' true positions to FILE (JSON lines, quadstack/sitl_truth.py)")


def run(args) -> int:
    from quadstack.sitl import main as sitl_main

    return sitl_main(args)

"""`quadstack signing setup|off`: give a vehicle a MAVLink 2 signing key (SETUP_SIGNING) or turn signing off."""

import sys

from quadstack.addresses import send_address
from quadstack.commands.arguments import checked


def add_arguments(parser) -> None:
    parser.add_argument("action", choices=["setup", "off"])
    parser.add_argument("--vehicle", required=True, metavar="udp:HOST:PORT", type=checked(send_address), help="the vehicle's UDP address")
    parser.add_argument("--passphrase", metavar="TEXT", help="setup: the new key is SHA-256(TEXT), as MAVProxy's")
    parser.add_argument("--key-file", metavar="FILE", help="setup: the passphrase is FILE's first line")
    parser.add_argument("--current-passphrase", metavar="TEXT",
                        help="the vehicle's current passphrase, when it signs already (required then)")
    parser.add_argument("--current-key-file", metavar="FILE", help="the same, from FILE's first line")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle (default 10)")


def run(args) -> int:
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

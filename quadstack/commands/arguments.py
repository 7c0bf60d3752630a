"""What several subcommands' arguments share: argparse types and the one-line refusal of a bad input."""

import argparse
import sys


def refuse(command: str, message: str) -> int:
    """A bad argument or input file found after parsing: one line on stderr, exit status 2 (argparse's)."""
    print(f"quadstack {command}: {message}", file=sys.stderr, flush=True)
    return 2


def checked(parse):
    """An argparse type: the argument's text, once `parse` (e.g. a quadstack.addresses parser) accepts it."""
    def check(text: str) -> str:
        try:
            parse(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        return text
    return check


def port(text: str) -> int:
    """An argparse type: a TCP or UDP port, 0..65535 (0: any free one)."""
    if not (text.isascii() and text.isdigit()) or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number 0..65535")
    return int(text)


def vehicle_counts(text: str) -> tuple[int, ...]:
    """An argparse type: one vehicle count, or several separated by commas (a benchmark's fleet sizes), each >= 1."""
    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a count or a comma-separated list of counts") from None
    if min(counts) < 1:
        raise argparse.ArgumentTypeError(f"fleet sizes must be at least 1: {text}")
    return counts


def add_gust_arguments(parser, what: str = "") -> None:
    """--gusts and --gust-seed S (sim/gusts.py); `what`: the help's note on where they apply."""
    parser.add_argument("--gusts", action="store_true",
                        help=f"{what}fly in indoor airflow (sim/gusts.py: up to 0.4 N and 0.25 N m); default still air")
    parser.add_argument("--gust-seed", type=int, default=None, metavar="S",
                        help="seed of the gusts (implies --gusts; default: --seed)")


def gust_seed(args) -> int | None:
    """The gusts' seed of add_gust_arguments's options: --gust-seed, else --seed with --gusts; None: still air."""
    if args.gust_seed is not None:
        return args.gust_seed
    return args.seed if args.gusts else None

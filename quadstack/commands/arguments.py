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

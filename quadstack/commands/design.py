"""`quadstack design TARGET`: offline controller design, one module per design."""

from quadstack.commands.parser import Command, add_commands

DESIGNS = [
    Command("mu", "quadstack.commands.design_mu", "the mu-synthesis controllers of 2.5 (progress on stderr, a JSON "
                                                  "line per channel)"),
]


def add_arguments(parser) -> None:
    add_commands(parser, DESIGNS, dest="target")

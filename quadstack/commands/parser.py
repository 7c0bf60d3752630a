"""The command line's parsers: argparse with one-line errors, and subcommands whose module is imported only
when the subcommand is chosen (or its --help asked for), so that `quadstack params` does not load the
simulator nor `quadstack bench sim` the browser."""

import argparse
import importlib
from typing import NamedTuple


class Command(NamedTuple):
    """One row of a table of subcommands."""

    name: str
    module: str  # declares add_arguments(parser) and, unless it only holds subcommands, run(args) -> exit status
    help: str


class CommandParser(argparse.ArgumentParser):
    """argparse, its errors in one line: 'quadstack sitl: error: argument --gcs: ...', exit status 2. Given a
    `module`, its arguments are declared by that module on first use."""

    def __init__(self, *args, module: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self._module = module

    def _declare(self) -> None:
        if self._module is None:
            return
        module, self._module = importlib.import_module(self._module), None
        module.add_arguments(self)
        if hasattr(module, "run"):
            self.set_defaults(run=module.run)

    def parse_known_args(self, args=None, namespace=None):
        self._declare()
        return super().parse_known_args(args, namespace)

    def format_help(self) -> str:
        self._declare()
        return super().format_help()

    def format_usage(self) -> str:
        self._declare()
        return super().format_usage()

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_commands(parser: argparse.ArgumentParser, commands: list[Command], dest: str) -> None:
    """Give `parser` the subcommands of the table (required), the chosen one's name in args.`dest`."""
    sub = parser.add_subparsers(dest=dest, required=True, parser_class=CommandParser)
    for command in commands:
        sub.add_parser(command.name, help=command.help, module=command.module)

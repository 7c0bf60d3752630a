"""The `quadstack` command line: the table of its subcommands. Each row names the module that declares the
subcommand's arguments and runs it (quadstack/commands/parser.py); adding a subcommand is one row."""

import sys

from quadstack.commands.parser import Command, CommandParser, add_commands

COMMANDS = [
    Command("fly", "quadstack.commands.fly", "fly a mission headless and print its metrics as one JSON line"),
    Command("bench", "quadstack.bench", "benchmarks that print one JSON line"),
    Command("sitl", "quadstack.commands.sitl", "run simulated vehicles that speak MAVLink 2 over UDP"),
    Command("gcs", "quadstack.commands.gcs", "serve the browser ground station (viser)"),
    Command("signing", "quadstack.commands.signing",
            "MAVLink 2 signing: give a vehicle a key (SETUP_SIGNING) or turn it off"),
    Command("up", "quadstack.commands.up", "SITL vehicles and the ground station together"),
    Command("params", "quadstack.commands.params", "print the parameter registry's metadata as JSON"),
    Command("log", "quadstack.commands.log",
            "inspect, plot, export, compare and recover on-board flight logs (MCAP)"),
    Command("replay", "quadstack.commands.replay",
            "the ground station's 3D view driven by flight logs (a second log is overlaid)"),
    Command("formation", "quadstack.commands.formation", "formation change planning (chapter 4.4-4.6)"),
    Command("positioning", "quadstack.commands.positioning", "the indoor positioning system (chapter 3)"),
    Command("design", "quadstack.commands.design", "offline controller design"),
    Command("compare", "quadstack.commands.compare",
            "fly backstepping and the mu controllers on the same seeds and print a JSON line of metrics each"),
    Command("fuzz", "quadstack.commands.fuzz", "feed hostile datagrams to the vehicle and the positioning "
                                               "service, check their invariants and print one JSON line (exit 1 "
                                               "on any violation)"),
]


def build_parser() -> CommandParser:
    parser = CommandParser(prog="quadstack", description="Indoor quadrotor SITL flight stack.")
    add_commands(parser, COMMANDS, dest="command")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

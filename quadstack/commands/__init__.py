"""The `quadstack` subcommands, one module each: `add_arguments(parser)` declares its arguments, `run(args)`
runs it and returns the exit status. `quadstack/cli.py` is their table."""

"""`quadstack params`: the parameter registry's metadata as JSON (what ground stations get)."""

import json

from flightstack.params import ParamRegistry


def add_arguments(parser) -> None:
    """No arguments."""


def run(args) -> int:
    print(json.dumps(ParamRegistry().metadata(), indent=1))
    return 0

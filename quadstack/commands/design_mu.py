"""`quadstack design mu`: the offline mu-synthesis design of section 2.5 (needs the `design` extra).

Progress goes to stderr; at the end one JSON line per channel (gamma, mu mixed and complex, orders, fastest
poles, seconds). --out writes the data file the flight stack loads (flightstack/control/mu.py).
"""

import json
import sys
from pathlib import Path

CHOICES = ("x", "y", "z", "psi", "all")


def add_arguments(parser) -> None:
    parser.add_argument("--channel", choices=CHOICES, default="all", help="channel to design (default all; y comes "
                                                                          "from x)")
    parser.add_argument("--out", metavar="FILE", help="write the controllers as JSON (the shipped file is "
                                                      "flightstack/control/mu_controllers.json)")


def run(args) -> int:
    if args.out and not Path(args.out).resolve().parent.is_dir():
        print(f"quadstack design mu: --out {args.out}: no such directory", file=sys.stderr, flush=True)
        return 2
    try:
        from flightstack.control.mu_design.design import design_channel, design_y, shipped_data
    except ImportError as err:
        print(f"quadstack design mu: {err}; install the design extra (pip install -e '.[design]')",
              file=sys.stderr, flush=True)
        return 2

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    wanted = ("x", "y", "z", "psi") if args.channel == "all" else (args.channel,)
    designs = []
    for channel in ("x", "z", "psi"):
        if channel in wanted or (channel == "x" and "y" in wanted):
            design = design_channel(channel, progress)
            if channel in wanted:
                designs.append(design)
            if channel == "x" and "y" in wanted:
                designs.append(design_y(design, progress))
    designs.sort(key=lambda d: ("x", "y", "z", "psi").index(d.channel))
    if args.out:
        Path(args.out).write_text(json.dumps(shipped_data(designs), indent=1) + "\n")
    for design in designs:
        print(json.dumps(design.summary()), flush=True)
    return 0

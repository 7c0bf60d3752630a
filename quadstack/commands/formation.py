"""`quadstack formation plan`: a formation change planned, validated and printed as one JSON line; `quadstack
formation run`: one flown over MAVLink (quadstack/formation_run.py)."""


def _plan(args) -> int:
    from quadstack.formation_plan import run

    return run(args)


def add_arguments(parser) -> None:
    formation_sub = parser.add_subparsers(dest="action", required=True)
    fplan = formation_sub.add_parser("plan", help="plan a formation change, validate it, print one JSON line")
    source = fplan.add_mutually_exclusive_group(required=True)
    source.add_argument("--vehicles", type=int, help="vehicles of a seeded instance (4.6.1; with --malfunctioning 4.6.2)")
    source.add_argument("--instance", metavar="FILE", help="an instance file (JSON, see formation/instance.py)")
    fplan.add_argument("--seed", type=int, default=0, help="seed of the instance (default 0)")
    fplan.add_argument("--malfunctioning", type=int, default=0, help="malfunctioning vehicles (default 0)")
    fplan.add_argument("--planner", choices=["thesis", "capt"], default="thesis")
    fplan.add_argument("--json", metavar="FILE", help="write the plan (steps, every vehicle's (t, x, y, z) path)")
    fplan.add_argument("--plot", metavar="DIR", help="write Figs. 4.14-4.19 as PNG files to DIR")
    fplan.add_argument("--routes-per-start", type=int, default=5, help="preselected routes per start (default 5)")
    fplan.add_argument("--node-budget", type=int, default=5000, help="clique search nodes per step (default 5000)")
    fplan.add_argument("--clique-total", type=float, metavar="S", help="clique time limit after the first candidate")
    fplan.add_argument("--clique-idle", type=float, metavar="S", help="clique time limit without a better candidate")
    fplan.add_argument("--virtual-radius", type=float, default=2.0,
                       help="virtual-target sphere radius around fixed points, in ds (default 2, as 4.6.2)")
    fplan.add_argument("--no-virtual-targets", action="store_true", help="plan without virtual targets")
    fplan.set_defaults(run=_plan)
    frun = formation_sub.add_parser("run", help="fly a formation plan over MAVLink (OFFBOARD on simulated time), "
                                                "HOLD all when two estimates come too close; one JSON line")
    from quadstack import formation_run

    formation_run.add_arguments(frun)
    frun.set_defaults(run=formation_run.run)

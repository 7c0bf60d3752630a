"""`quadstack bench NAME`: the benchmarks, one module each (its arguments, its measurement, its one JSON line),
and what those that run the system from outside share (`harness.py`, `viser_frames.py`)."""

from quadstack.commands.parser import Command, add_commands

BENCHMARKS = [
    Command("sim", "quadstack.bench.sim", "real-time factor of N vehicles flying headless in one process"),
    Command("stack", "quadstack.bench.stack", "the flight stack's cost per vehicle-step: N vehicles in one "
                                              "FleetStack against N lone stacks, on recorded inputs"),
    Command("mavlink", "quadstack.bench.mavlink", "parameter download, 100 Hz ATTITUDE and a fleet's telemetry, "
                                                  "from a MAVLink client in another process"),
    Command("gcs", "quadstack.bench.gcs", "the ground station in headless Chromium: pose rate, parameter "
                                          "confirmation"),
    Command("mavlink-log", "quadstack.bench.log_download", "a log download by MAVProxy and by MAVSDK from the "
                                                           "SITL: kB/s and the share asked for again"),
    Command("log", "quadstack.bench.log", "what the on-board flight log costs the pentagon flight"),
    Command("replay", "quadstack.bench.replay", "seeking in a long flight log, on the server and in the browser"),
    Command("positioning", "quadstack.bench.positioning", "Table 3.3: every pose method against the ML fit"),
    Command("positioning-service", "quadstack.bench.positioning_service",
            "the positioning service's rate and latency under N vehicles"),
    Command("formation", "quadstack.bench.formation", "the formation planner and CAPT on seeded instances"),
    Command("signing", "quadstack.bench.signing", "what MAVLink 2 signing costs per frame"),
    Command("sitl", "quadstack.bench.sitl", "a fleet's SITL at speed 1 from a ground station: late steps, "
                                            "telemetry rates, memory per vehicle"),
]


def add_arguments(parser) -> None:
    add_commands(parser, BENCHMARKS, dest="target")

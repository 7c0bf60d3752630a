"""The pentagon flight's PNG figures (logs.figures drawn from its in-memory record)."""

from pathlib import Path

from logs.figures import write_figures
from quadstack.pentagon import PentagonFlight
from sim.vehicle_model import GRAVITY, QuadrotorParams

__all__ = ["write_plots"]


def write_plots(flight: PentagonFlight, out_dir: str | Path) -> list[Path]:
    """Write the eight PNG figures of `flight` into `out_dir` (created if needed); return their paths."""
    return write_figures(flight.record.arrays(), out_dir, flight.pentagon.vertices(), QuadrotorParams().mass * GRAVITY,
                         "Pentagon flight")

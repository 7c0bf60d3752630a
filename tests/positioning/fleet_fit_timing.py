"""CPU per instant of the compiled fleet call (positioning/fleet_fit.py) and of its stages, on recorded instants:
`PYTHONPATH=. python -m tests.positioning.fleet_fit_timing [--vehicles 10,25,100]`.

The instants are recorded as the service calls the fleet (test_fleet_fit's grid of vehicles read by the room's
units, the windows predicted and locked), 20 instants in; each stage is timed by a compiled loop over the
vehicles (py-spy cannot see inside numba), CPU time (process_time), the best of 7 passes over 40 instants and
their median. Stages: the rays and their triangulation, the pose (those plus the structure step and the two
extractions), the fit (the pose plus its normal matrix, inverse and w-tests), and fit_instant itself (every
rejection, the covariance, the windows and the outputs).
"""

import argparse
import time

import numpy as np
from numba import njit

from positioning import fleet_fit
from positioning.marker import _rays, _solve_rays
from positioning.service import PositioningService
from quadstack.positioning_calibrate import ROOM_SEED, room_units
from quadstack.unit_emitter import UnitEmitter, marker_frequencies, room_sensor_units
from tests.positioning.test_fleet_fit import _fleet_states


def recorded_instants(vehicles: int, count: int = 40, skip: int = 20) -> tuple[fleet_fit.FleetFit, list]:
    """The service's fleet and count instants (uv, area, variance, outliers) of vehicles, as it called it."""
    ids = list(range(1, vehicles + 1))
    service = PositioningService(room_units(ROOM_SEED), {k: marker_frequencies(k) for k in ids})
    emitter, fleet, instants = UnitEmitter(room_sensor_units(), ids, seed=vehicles), service._fleet, []

    def recording(uv, area, variance, outliers):
        instants.append((uv.copy(), area.copy(), variance.copy(), outliers.copy()))
        return fleet(uv, area, variance, outliers)

    service._fleet = recording
    for n in range(skip + count):
        for f in emitter.frames(n * 20_000_000, _fleet_states(vehicles, n * 0.02)):
            service.on_frame(f, n)
        service.tick(n)
        for answer in service.windows:
            emitter.apply(answer)
        service.windows.clear()
    return fleet, instants[skip:]


@njit
def _rays_stage(back, centres, uv, area):
    for k in range(len(uv)):
        dirs, seen, along, terms = _rays(back, centres, uv[k])
        _solve_rays(dirs, seen, along, terms, area[k], 2, 1)


@njit
def _pose_stage(back, centres, uv, area, body, virtual_length, tables, work):
    position, quaternion = np.zeros(3), np.zeros(4)
    for k in range(len(uv)):
        fleet_fit._pose(back, centres, uv[k], area[k], body, virtual_length, tables, work, position, quaternion)


@njit
def _fit_stage(P, back, centres, uv, area, body, virtual_length, tables, work):
    for k in range(len(uv)):
        fleet_fit._fit(P, back, centres, uv[k], area[k], body, virtual_length, tables, work)


def stage_times(fleet: fleet_fit.FleetFit, instants: list, passes: int = 7) -> dict[str, tuple[float, float]]:
    """Per stage: (best, median) ms of CPU per instant."""
    rig, layout = fleet.rig, fleet.layout
    stages = {
        "rays": lambda uv, area, v, o: _rays_stage(rig.back, rig.centres, uv, area),
        "pose": lambda uv, area, v, o: _pose_stage(rig.back, rig.centres, uv, area, layout.body,
                                                   layout.virtual_length, fleet.tables, fleet.work),
        "fit": lambda uv, area, v, o: _fit_stage(rig.P, rig.back, rig.centres, uv, area, layout.body,
                                                 layout.virtual_length, fleet.tables, fleet.work),
        "fit_instant": lambda uv, area, v, o: fleet(uv, area, v.copy(), o.copy()),
    }
    out = {}
    for name, run in stages.items():
        run(*instants[0])  # compiled
        times = []
        for _ in range(passes):
            start = time.process_time()
            for instant in instants:
                run(*instant)
            times.append((time.process_time() - start) / len(instants) * 1e3)
        out[name] = (min(times), float(np.median(times)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", default="10,25,100", help="fleet sizes, comma-separated")
    for vehicles in (int(v) for v in parser.parse_args().vehicles.split(",")):
        times = stage_times(*recorded_instants(vehicles))
        print(f"{vehicles} vehicles, ms CPU per instant (best/median): "
              + ", ".join(f"{name} {best:.3f}/{median:.3f}" for name, (best, median) in times.items()), flush=True)


if __name__ == "__main__":
    main()

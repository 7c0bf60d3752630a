"""A lockstep vehicle's flight log: the step record (quadstack/step_record.py) handed to logs/flight_log.py,
one row published per control step, and the vehicle's metadata, mission and parameters."""

import importlib.metadata
from datetime import datetime, timezone
from pathlib import Path

from flightstack.params import ParamRegistry
from logs import flight_log
from quadstack.step_record import STEP_RECORD, gathered_views, row_state

_NO_POWER = (-1, 0.0, 0.0)  # (time_ns, voltage, current) when no power-module sample came this step


def software_version() -> str:
    return importlib.metadata.version("quadstack")


def start_writers(count: int = 1) -> None:
    """Have count slots for vehicles' logs waiting, in a bounded pool of writer processes (logs.flight_log.start_writers)."""
    flight_log.start_writers(STEP_RECORD, count)


def log_level(severity: int) -> int:
    """foxglove.Log level of a MAV_SEVERITY: emergency, alert, critical -> 5 fatal, error -> 4, warning -> 3,
    notice, info -> 2, debug -> 1."""
    return (5, 5, 5, 4, 3, 2, 2, 1)[min(max(severity, 0), 7)]


class FlightLogger:
    """Logs one flight of one LockstepVehicle to the MCAP file `path`: a row of STEP_RECORD per control step
    from its first estimate on, the events, and parameters (all of `registry` at the start, then every change
    `step` sees)."""

    def __init__(self, path: str | Path, seed: int, vehicle_id: int, parameter_file: str | Path | None,
                 registry: ParamRegistry, start_ns: int = 0, name: str | None = None):
        """start_ns: simulated time of the start (events before the first step carry it); name: the log
        lines' source (default vehicle-{vehicle_id})."""
        metadata = {"seed": str(seed), "software_version": software_version(), "vehicle_id": str(vehicle_id),
                    "parameter_file": "" if parameter_file is None else str(parameter_file),
                    "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        self._log = log = flight_log.FlightLogger(path, STEP_RECORD, metadata, registry, start_ns,
                                                  name or f"vehicle-{vehicle_id}")
        self.path = log.path
        self._registry = registry
        self._publish = log.publish
        self._nav = self._index = self._phase = None  # the navigator, item and phase of the last row ...
        self._nav_state = (0, -1, -1)  # ... and its row state, active tag and waypoint
        self.status, self.log_line, self.params, self.close = log.status, log.log_line, log.params, log.close

    @property
    def rows(self) -> int:
        """Rows published to the writer so far."""
        return self._log.rows

    @property
    def time_ns(self) -> int:
        return self._log.time_ns

    def step(self, vehicle) -> None:
        """Log the control step the LockstepVehicle has just run (nothing before its estimator starts)."""
        stack, log = vehicle.stack, self._log
        if not log.bound:
            if stack.estimator.state is None or log.detached:
                return
            log.bind(gathered_views(vehicle))
        nav = stack.navigator
        if nav is None:
            state, tag, waypoint = stack.armed, -1, -1
        elif nav is self._nav and nav.index == self._index and nav.phase is self._phase:
            state, tag, waypoint = self._nav_state
        else:  # the navigator moved on: what the row says of it, found once (PHASES.index searches the phases)
            self._nav, self._index, self._phase = nav, nav.index, nav.phase
            state, tag, waypoint = self._nav_state = row_state(nav, stack.armed)
        pose, power = vehicle.pose, vehicle.power
        if power is None:
            power = _NO_POWER
        while self._publish(log.table_address, stack.last_rotor_speeds, vehicle.volts, vehicle.world.time_ns, state,
                            tag, waypoint, -1 if pose is None else pose.time_ns, vehicle.pose_external, power[0], power[1],
                            power[2]) < 0:
            if not log.await_room():
                return
        if self._registry.version != log.param_version:
            log.check_params()

    def mission(self, items) -> None:
        """The mission the vehicle holds (flightstack.mission.MissionItem list, K_E)."""
        self._log.mission([
            (it.kind.value, tuple(map(float, it.position)), None if it.yaw != it.yaw else float(it.yaw), int(it.tag))
            for it in items])

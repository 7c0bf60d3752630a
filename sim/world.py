"""One simulated vehicle in its room: integrates the dynamics and samples every sensor at its own rate.

The battery (sim/battery.py) is drained by the motors between samples; its terminal voltage replaces
QuadrotorParams.battery_volts as the motors' voltage limit, and a power module reports it at 10 Hz.

Time is integer nanoseconds of simulation time. `advance` holds the motor voltages for an interval
(zero-order hold, as the ESCs would) and returns the sensor samples taken inside it.

A World is a handle on one row of a sim.fleet.FleetWorld (a fleet of its own unless given one): the same
compiled code advances a vehicle alone and in a fleet.
"""

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sim import battery as batteries
from sim import dynamics
from sim import fleet as fleets
from sim.battery import BatterySpec
from sim.fleet import GUST_COLUMNS, PHYSICS_STEP_NS, POWER_RATE_HZ, ROW, SAMPLES, SCHEDULE, FleetWorld
from sim.gusts import Gusts
from sim.sensors import (
    ImuSample,
    ImuSpec,
    NoiseSource,
    PoseSample,
    PositioningSpec,
    RotorSample,
    SensorSuite,
    TachometerSpec,
)
from sim.vehicle_model import QuadrotorParams


@dataclass
class SensorBatch:
    """Samples taken during one `advance`, oldest first."""

    imu: list = field(default_factory=list)
    pose: list = field(default_factory=list)
    rotors: list = field(default_factory=list)
    power: list = field(default_factory=list)


class PowerSample(NamedTuple):
    """Battery voltage (V) and current (A) from the power module."""

    time_ns: int
    voltage: float
    current: float


class World:
    """The true state of one vehicle and its sensors: a row of a FleetWorld."""

    def __init__(
        self,
        seed: int | np.random.SeedSequence = 0,
        params: QuadrotorParams = QuadrotorParams(),
        imu: ImuSpec = ImuSpec(),
        positioning: PositioningSpec = PositioningSpec(),
        tachometer: TachometerSpec = TachometerSpec(),
        battery: BatterySpec = BatterySpec(),
        initial_state: np.ndarray | None = None,
        physics_step_ns: int = PHYSICS_STEP_NS,
        fleet: FleetWorld | None = None,
        gusts: Gusts | None = None,
    ):
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self.params = dynamics.as_params(params)
        self.sensors = sn = SensorSuite(imu, positioning, tachometer, seq)
        self.battery_spec = battery
        charge = batteries.full(battery)
        consts = fleets.CONSTS.pack(params=dynamics.pack(self.params), mount_rot=sn.mount_rot, mount_pos=sn.mount_pos,
                                    biases=sn.biases, std=sn.std)
        consts[fleets.CONSTS_BATTERY_VOLTS] = charge.voltage
        power_noise = NoiseSource(np.random.default_rng(seq.spawn(1)[0]), 2)
        periods = tuple(int(round(1e9 / rate)) for rate in (imu.rate_hz, positioning.rate_hz, tachometer.rate_hz,
                                                             POWER_RATE_HZ))
        state = dynamics.initial_state(self.params) if initial_state is None else initial_state
        self.fleet = FleetWorld() if fleet is None else fleet
        self.row = self.fleet.add(state, consts, charge, batteries.pack_spec(battery), periods, physics_step_ns,
                                  (sn.imu_noise, sn.pose_noise, sn.tach_noise, power_noise))
        self._rows = np.array([self.row])
        if gusts is not None:
            self.fleet.gusts[self.row] = gusts

    @property
    def gusts(self) -> Gusts | None:
        """The airflow held over each advance; None: still air."""
        return self.fleet.gusts.get(self.row)

    @property
    def disturbance(self) -> np.ndarray:
        """The gusts held over the last advance (sim.gusts.GUST: force N in K_E, torque N m in K_h), a view."""
        return self.fleet.floats[self.row, GUST_COLUMNS]

    @property
    def state(self) -> np.ndarray:
        """The true state (sim.dynamics.STATE), a writable view of the fleet's row."""
        return self.fleet.floats[self.row, _STATE]

    @property
    def volts(self) -> np.ndarray:
        """The motor voltages held (V, motors 1..4)."""
        return self.fleet.floats[self.row, _VOLTS]

    @property
    def samples(self) -> np.ndarray:
        """The last advance's SAMPLES row (sim.fleet.SAMPLES), a view the next advance overwrites."""
        return self.fleet.floats[self.row, _SAMPLES]

    @property
    def time_ns(self) -> int:
        return int(self.fleet.schedule[self.row, _TIME])

    @property
    def physics_step_ns(self) -> int:
        return int(self.fleet.schedule[self.row, _PHYSICS])

    @property
    def battery(self) -> batteries.BatteryState:
        return batteries.BatteryState(*map(float, self.fleet.floats[self.row, _BATTERY]))

    @battery.setter
    def battery(self, state: batteries.BatteryState) -> None:
        """Replace the battery's state (the motors' limit follows at the next physics interval)."""
        self.fleet.floats[self.row, _BATTERY] = state

    def fit_battery(self, spec: BatterySpec) -> None:
        """Replace the pack by a new one of `spec` at its initial charge (the motors' limit follows at once)."""
        charge = batteries.full(spec)
        self.battery_spec = spec
        self.fleet.floats[self.row, _BATTERY_SPEC] = batteries.pack_spec(spec)
        self.battery = charge
        self.fleet.floats[self.row, _CONSTS.start + fleets.CONSTS_BATTERY_VOLTS] = charge.voltage

    def advance_period(self, volts: np.ndarray, dt_ns: int) -> np.ndarray:
        """Hold `volts` (V, motors 1..4) for dt_ns as the fleet does; the period's SAMPLES row (a view)."""
        f = self.fleet
        f.floats[self.row, _VOLTS] = volts
        f.hold_gusts(self._rows)
        f.advance_rows(self._rows, dt_ns)
        return f.floats[self.row, _SAMPLES]

    def advance(self, volts: np.ndarray, dt_ns: int) -> SensorBatch:
        """Hold `volts` (V, motors 1..4) for dt_ns and return the samples taken meanwhile.

        Piecewise, one sampling instant at a time, so that each sample is kept; the arithmetic is advance_period's.
        """
        f, r = self.fleet, self.row
        f.floats[r, _VOLTS] = volts
        f.hold_gusts(self._rows)
        schedule, row = f.schedule[r], f.floats[r]
        end = int(schedule[_TIME]) + dt_ns
        batch = SensorBatch()
        if dt_ns <= 0:  # no sampling instant inside: only the power module may sample
            f.advance_rows(self._rows, dt_ns)
        while (now := int(schedule[_TIME])) < end:
            target = min(int(schedule[_NEXT_IMU:_NEXT_TACH + 1].min()), end)
            due = schedule[_NEXT_IMU:_NEXT_TACH + 1] == target
            f.advance_rows(self._rows, target - now, sense_power=target == end)
            if due[0]:
                batch.imu.append(ImuSample(target, row[_GYRO].copy(), row[_ACCEL].copy()))
            if due[1]:
                batch.pose.append(PoseSample(target, row[_POSE_POS].copy(), row[_POSE_ATT].copy()))
            if due[2]:
                batch.rotors.append(RotorSample(target, row[_ROTORS].copy()))
        if row[_HAS_POWER]:
            batch.power.append(PowerSample(int(row[_POWER_TIME]), float(row[_POWER_VOLTAGE]),
                                           float(row[_POWER_CURRENT])))
        return batch

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.sensors.gyro_bias

    @property
    def accel_bias(self) -> np.ndarray:
        return self.sensors.accel_bias


_STATE, _VOLTS, _BATTERY, _BATTERY_SPEC, _SAMPLES, _CONSTS = (ROW[name] for name in (
    "state", "volts", "battery", "battery_spec", "samples", "consts"))
_S0 = _SAMPLES.start
_GYRO, _ACCEL, _ROTORS, _POSE_POS, _POSE_ATT = (slice(_S0 + SAMPLES[name].start, _S0 + SAMPLES[name].stop)
                                                for name in ("gyro", "accel", "rotor_speeds", "pose_position",
                                                             "pose_attitude"))
_HAS_POWER, _POWER_TIME, _POWER_VOLTAGE, _POWER_CURRENT = (_S0 + SAMPLES.start(name) for name in (
    "has_power", "power_time_ns", "power_voltage", "power_current"))
_TIME, _PHYSICS = SCHEDULE.start("time_ns"), SCHEDULE.start("physics_step_ns")
_NEXT_IMU, _NEXT_TACH = SCHEDULE.start("next_ns"), SCHEDULE.start("next_ns") + 2


__all__ = ["World", "SensorBatch", "ImuSample", "PoseSample", "RotorSample"]

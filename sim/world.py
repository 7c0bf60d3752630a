"""One simulated vehicle in its room: integrates the dynamics and samples every sensor at its own rate.

Time is integer nanoseconds of simulation time. `advance` holds the motor voltages for an interval
(zero-order hold, as the flight stack's DAC/ESC would) and returns the sensor samples taken inside it.
"""

from dataclasses import dataclass, field

import numpy as np

from sim import dynamics
from sim.sensors import (
    Imu,
    ImuSample,
    ImuSpec,
    PoseSample,
    Positioning,
    PositioningSpec,
    RotorSample,
    Tachometer,
    TachometerSpec,
)
from sim.vehicle_model import QuadrotorParams

#: Physics step. RK4 at 2 ms: halving it moves the pentagon flight's path by < 1e-6 m
#: (tests/sim/test_integrator.py); the fastest eigenvalue of the vehicle is about 10 1/s.
PHYSICS_STEP_NS = 2_000_000


@dataclass
class SensorBatch:
    """Samples taken during one `advance`, oldest first."""

    imu: list = field(default_factory=list)
    pose: list = field(default_factory=list)
    rotors: list = field(default_factory=list)


class _Schedule:
    def __init__(self, rate_hz: float):
        self.period_ns = int(round(1e9 / rate_hz))
        self.next_ns = self.period_ns


class World:
    """The true state of one vehicle and its sensors."""

    def __init__(
        self,
        seed: int | np.random.SeedSequence = 0,
        params: QuadrotorParams = QuadrotorParams(),
        imu: ImuSpec = ImuSpec(),
        positioning: PositioningSpec = PositioningSpec(),
        tachometer: TachometerSpec = TachometerSpec(),
        initial_state: np.ndarray | None = None,
        physics_step_ns: int = PHYSICS_STEP_NS,
    ):
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        imu_seq, pos_seq, tach_seq = seq.spawn(3)
        self.params = dynamics.as_params(params)
        self.imu = Imu(imu, np.random.default_rng(imu_seq))
        self.positioning = Positioning(positioning, np.random.default_rng(pos_seq))
        self.tachometer = Tachometer(tachometer, np.random.default_rng(tach_seq))
        self._schedules = (
            (_Schedule(imu.rate_hz), self._sample_imu),
            (_Schedule(positioning.rate_hz), self._sample_pose),
            (_Schedule(tachometer.rate_hz), self._sample_rotors),
        )
        self.state = dynamics.initial_state(self.params) if initial_state is None else initial_state.copy()
        self.time_ns = 0
        self.volts = np.zeros(4)
        self.physics_step_ns = physics_step_ns

    def advance(self, volts: np.ndarray, dt_ns: int) -> SensorBatch:
        """Hold `volts` (V, motors 1..4) for dt_ns and return the samples taken meanwhile."""
        self.volts = np.asarray(volts, dtype=float)
        end = self.time_ns + dt_ns
        batch = SensorBatch()
        while self.time_ns < end:
            event = min(s.next_ns for s, _ in self._schedules)
            target = min(event, end)
            self._integrate(target - self.time_ns)
            for schedule, sample in self._schedules:
                if schedule.next_ns == self.time_ns:
                    sample(batch)
                    schedule.next_ns += schedule.period_ns
        return batch

    def _integrate(self, dt_ns: int) -> None:
        if dt_ns <= 0:
            return
        substeps = -(-dt_ns // self.physics_step_ns)
        self.state = dynamics.step(self.state, self.volts, self.params, dt_ns * 1e-9, substeps)
        self.time_ns += dt_ns

    def state_derivative(self) -> np.ndarray:
        """dx/dt now (true accelerations), with the floor's reaction where the vehicle rests."""
        resting = dynamics.is_resting(self.state, self.params)
        u = np.clip(self.volts, 0.0, self.params.battery_volts)
        return dynamics.derivative(self.state, u, self.params, resting)

    def _sample_imu(self, batch: SensorBatch) -> None:
        batch.imu.append(self.imu.sample(self.time_ns, self.state, self.state_derivative()))

    def _sample_pose(self, batch: SensorBatch) -> None:
        batch.pose.append(self.positioning.sample(self.time_ns, self.state))

    def _sample_rotors(self, batch: SensorBatch) -> None:
        batch.rotors.append(self.tachometer.sample(self.time_ns, self.state))


__all__ = ["World", "SensorBatch", "ImuSample", "PoseSample", "RotorSample"]

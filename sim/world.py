"""One simulated vehicle in its room: integrates the dynamics and samples every sensor at its own rate.

The battery (sim/battery.py) is drained by the motors between samples; its terminal voltage replaces
QuadrotorParams.battery_volts as the motors' voltage limit, and a power module reports it at 10 Hz.

Time is integer nanoseconds of simulation time. `advance` holds the motor voltages for an interval
(zero-order hold, as the ESCs would) and returns the sensor samples taken inside it.
"""

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from packing.layout import Layout
from sim import battery as batteries
from sim import dynamics
from sim.battery import BatterySpec
from sim.gusts import Gusts
from sim.sensors import (
    BIASES,
    STD,
    ImuSample,
    ImuSpec,
    NoiseSource,
    PoseSample,
    PositioningSpec,
    RotorSample,
    SensorSuite,
    TachometerSpec,
    imu_reading,
    pose_reading,
    tachometer_reading,
)
from sim.vehicle_model import QuadrotorParams

#: Physics step. RK4 at 2 ms: the vehicle's fastest eigenvalues are about 10 1/s (rotors, rotational
#: drag), so h * lambda = 0.02. Halving the step moves the closed-loop take-off and pentagon path by
#: 2.3e-5 m, all of it from the lift-off instant being resolved to one step; airborne, the RK4 error is
#: below 1e-9 m (tests/sim/test_integrator.py).
PHYSICS_STEP_NS = 2_000_000

_NO_NOISE = np.zeros(6)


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


POWER_RATE_HZ = 10.0
POWER_NOISE = (0.02, 0.05)  # V, A standard deviations


#: The readings integrate_and_sense writes: gyro, accel (K_s), pose position (K_E), attitude, rotor speeds, and
#: the motors' electrical power (W).
OUT = Layout([("gyro", 3), ("accel", 3), ("position", 3), ("attitude", 3), ("rotor_speeds", 4), ("power", 1)],
             size=17)
OUT_GYRO, OUT_ACCEL, OUT_POS, OUT_ATT, OUT_ROTORS = (OUT[name] for name in ("gyro", "accel", "position", "attitude",
                                                                           "rotor_speeds"))
OUT_POWER = OUT.start("power")
#: The noise vector: IMU (6), positioning (6), tachometer (4) standard normals.
NOISE = Layout([("imu", 6), ("pose", 6), ("tachometer", 4)], size=16)
NOISE_IMU, NOISE_POSE, NOISE_TACH = NOISE["imu"], NOISE["pose"], NOISE["tachometer"]
#: integrate_and_sense's constants: the packed QuadrotorParams, A_s, p_s, the IMU's biases, the noise stds.
CONSTS = Layout([("params", dynamics.N_PARAMS), ("mount_rot", (3, 3)), ("mount_pos", 3), ("biases", BIASES.size),
                 ("std", STD.size)])
_PARAMS, _MOUNT_ROT, _MOUNT_POS, _BIASES, _STD = (CONSTS[name] for name in CONSTS)
_MOUNT_ROT_SHAPE = CONSTS.shapes["mount_rot"]
_VEL, _OMEGA = dynamics.VEL, dynamics.OMEGA
_GUST = slice(_PARAMS.start + dynamics.GUST_PARAMS.start, _PARAMS.start + dynamics.GUST_PARAMS.stop)


@njit(cache=True)
def integrate_and_sense(x, volts, consts, noise, dt, substeps, out):
    """Advance x (in place) by dt (s) under volts, then read every sensor at the new instant into out (17).

    consts: packed QuadrotorParams, then A_s (9), p_s (3), biases (6), noise stds (7) of SensorSuite.
    The caller keeps the readings of the sensors that are due (their noise is zero otherwise, and nothing
    is drawn for them). One call with few arguments: numba's per-argument cost dominates at this size.
    """
    p = dynamics.unpack(consts[_PARAMS])
    mount_rot = consts[_MOUNT_ROT].reshape(_MOUNT_ROT_SHAPE)
    mount_pos = consts[_MOUNT_POS]
    biases = consts[_BIASES]
    std = consts[_STD]
    u = np.empty(4)
    for k in range(4):
        u[k] = min(max(volts[k], 0.0), p.battery_volts)
    x_new = dynamics.step(x, u, p, dt, substeps)
    v_old = x[_VEL].copy()
    w_old = x[_OMEGA].copy()
    x[:] = x_new
    dx = dynamics.derivative(x, u, p, dynamics.is_resting(x, p))
    # The accelerometer and the lever arm see the mean accelerations over the interval (what an
    # anti-aliased MEMS sensor delivers), so impulses such as a touchdown reach the estimator.
    dx[_VEL] = (x[_VEL] - v_old) / dt
    dx[_OMEGA] = (x[_OMEGA] - w_old) / dt
    gyro, accel = imu_reading(x, dx, mount_rot, mount_pos, biases, std, noise[NOISE_IMU])
    pos, att = pose_reading(x, std, noise[NOISE_POSE])
    out[OUT_GYRO] = gyro
    out[OUT_ACCEL] = accel
    out[OUT_POS] = pos
    out[OUT_ATT] = att
    out[OUT_ROTORS] = tachometer_reading(x, std, noise[NOISE_TACH])
    out[OUT_POWER] = batteries.motor_power(u, x[dynamics.ROTORS], p.k_omega1, p.k_u, p.rotor_inertia)


class World:
    """The true state of one vehicle and its sensors."""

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
        gusts: Gusts | None = None,
    ):
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self.params = dynamics.as_params(params)
        self.sensors = SensorSuite(imu, positioning, tachometer, seq)
        sn = self.sensors
        self._consts = CONSTS.pack(params=dynamics.pack(self.params), mount_rot=sn.mount_rot, mount_pos=sn.mount_pos,
                                   biases=sn.biases, std=sn.std)
        self._noise = np.zeros(NOISE.size)
        self._out = np.zeros(OUT.size)
        self.battery_spec = battery
        self.battery = batteries.full(battery)
        self._volts_index = QuadrotorParams._fields.index("battery_volts")
        self._consts[self._volts_index] = self.battery.voltage
        self._power_noise = NoiseSource(np.random.default_rng(seq.spawn(1)[0]), 2)
        self._power_period = int(round(1e9 / POWER_RATE_HZ))
        self._power_next = self._power_period
        self._periods = [int(round(1e9 / s.rate_hz)) for s in (imu, positioning, tachometer)]
        self._next = list(self._periods)
        self.state = dynamics.initial_state(self.params) if initial_state is None else initial_state.copy()
        self.time_ns = 0
        self.volts = np.zeros(4)
        self.physics_step_ns = physics_step_ns
        self.gusts = gusts  # airflow held over each advance; None: still air

    def advance(self, volts: np.ndarray, dt_ns: int) -> SensorBatch:
        """Hold `volts` (V, motors 1..4) for dt_ns and return the samples taken meanwhile."""
        self.volts = np.asarray(volts, dtype=float)
        if self.gusts is not None:
            self._consts[_GUST] = self.gusts.at(self.time_ns)
        end = self.time_ns + dt_ns
        batch = SensorBatch()
        s, noise, out = self.sensors, self._noise, self._out
        while self.time_ns < end:
            target = min(min(self._next), end)
            step_ns = target - self.time_ns
            imu_due, pose_due, tach_due = (n == target for n in self._next)
            noise[NOISE_IMU] = s.imu_noise.draw() if imu_due else 0.0
            noise[NOISE_POSE] = s.pose_noise.draw() if pose_due else 0.0
            noise[NOISE_TACH] = s.tach_noise.draw() if tach_due else 0.0
            integrate_and_sense(self.state, self.volts, self._consts, noise, step_ns * 1e-9,
                                -(-step_ns // self.physics_step_ns), out)
            self.battery = batteries.discharge(self.battery_spec, self.battery, float(out[OUT_POWER]), step_ns * 1e-9)
            self._consts[self._volts_index] = self.battery.voltage
            self.time_ns = target
            if imu_due:
                batch.imu.append(ImuSample(target, out[OUT_GYRO].copy(), out[OUT_ACCEL].copy()))
                self._next[0] += self._periods[0]
            if pose_due:
                batch.pose.append(PoseSample(target, out[OUT_POS].copy(), out[OUT_ATT].copy()))
                self._next[1] += self._periods[1]
            if tach_due:
                batch.rotors.append(RotorSample(target, out[OUT_ROTORS].copy()))
                self._next[2] += self._periods[2]
        if self.time_ns >= self._power_next:
            n = self._power_noise.draw()
            b = self.battery
            batch.power.append(PowerSample(self.time_ns, b.voltage + POWER_NOISE[0] * n[0], b.current + POWER_NOISE[1] * n[1]))
            self._power_next += self._power_period
        return batch

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.sensors.gyro_bias

    @property
    def accel_bias(self) -> np.ndarray:
        return self.sensors.accel_bias


__all__ = ["World", "SensorBatch", "ImuSample", "PoseSample", "RotorSample"]

"""The worlds of N vehicles as arrays, one row per vehicle, advanced together by one compiled call.

A row holds a vehicle's true state, its packed constants (QuadrotorParams, IMU mounting, biases, noise
stds), its battery, the motor voltages held, its sensor schedules (integer ns) and its blocks of standard
normals. `FleetWorld.advance` runs, for every row, what one vehicle's world does in an interval: the sensor
schedule (each sensor at its own rate), the physics between sampling instants, the battery discharge and the
10 Hz power module; it writes the row's SAMPLES (the period's aggregate, what the flight stack takes).

Rows are independent and every row runs the same compiled code, so a vehicle's run does not depend on the
fleet's size or its row. Noise: each vehicle keeps its own Generators, drawn in blocks of NOISE_BLOCK vectors
as sim.sensors.NoiseSource draws them; the kernel consumes a row's blocks and stops that row when a block it
needs is used up, Python refills that block (an event, once per 41 s of a 100 Hz sensor) and the row goes on
where it stopped.

The arrays grow by doubling when a vehicle is added beyond the capacity: sim.world.World handles index them
on every access, but an array taken from them (a `.state` view) belongs to the arrays of before the growth.
"""

import numpy as np
from numba import njit

from packing.layout import Layout
from sim import battery as batteries
from sim import dynamics, sensors
from sim.gusts import Gusts
from sim.sensors import BIASES, NOISE_BLOCK, STD, NoiseSource
from sim.vehicle_model import QuadrotorParams

#: Physics step. RK4 at 2 ms: the vehicle's fastest eigenvalues are about 10 1/s (rotors, rotational
#: drag), so h * lambda = 0.02. Halving the step moves the closed-loop take-off and pentagon path by
#: 2.3e-5 m, all of it from the lift-off instant being resolved to one step; airborne, the RK4 error is
#: below 1e-9 m (tests/sim/test_integrator.py).
PHYSICS_STEP_NS = 2_000_000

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
_VEL0, _OMEGA0, _STATE_SIZE = dynamics.VEL.start, dynamics.OMEGA.start, dynamics.STATE_SIZE
#: Where the battery's terminal voltage goes in CONSTS: QuadrotorParams.battery_volts, the motors' limit.
CONSTS_BATTERY_VOLTS = CONSTS.start("params") + QuadrotorParams._fields.index("battery_volts")


#: integrate_and_sense's scratch rows (WORK_ROWS, STATE_SIZE): sim.dynamics.step_into's, the derivative at the
#: new instant, the state before the interval, the saturated voltages (first 4).
_WORK_DX, _WORK_X_OLD, _WORK_VOLTS = dynamics.RK4_ROWS, dynamics.RK4_ROWS + 1, dynamics.RK4_ROWS + 2
WORK_ROWS = dynamics.RK4_ROWS + 3


@njit(cache=True)
def integrate_and_sense(x, volts, p, consts, noise, dt, substeps, out, work):
    """Advance x (in place) by dt (s) under volts, then read every sensor at the new instant into out (17).

    consts: packed QuadrotorParams, then A_s (9), p_s (3), biases (6), noise stds (7) of SensorSuite; p: its
    QuadrotorParams unpacked (dynamics.unpack, once per period: the motors' voltage limit, which the battery
    moves within a period, is read from consts).
    work: (WORK_ROWS, STATE_SIZE) scratch, overwritten (nothing is allocated).
    The caller keeps the readings of the sensors that are due (their noise is zero otherwise, and nothing
    is drawn for them).
    """
    mount_rot = consts[_MOUNT_ROT].reshape(_MOUNT_ROT_SHAPE)
    mount_pos = consts[_MOUNT_POS]
    biases = consts[_BIASES]
    std = consts[_STD]
    dx, x_old, u = work[_WORK_DX], work[_WORK_X_OLD], work[_WORK_VOLTS]
    for k in range(4):
        u[k] = min(max(volts[k], 0.0), consts[CONSTS_BATTERY_VOLTS])
    for i in range(_STATE_SIZE):
        x_old[i] = x[i]
    dynamics.step_into(x, u, p, dt, substeps, work)
    dynamics.derivative_into(x, u, p, dynamics.is_resting(x, p), dx)
    # The accelerometer and the lever arm see the mean accelerations over the interval (what an
    # anti-aliased MEMS sensor delivers), so impulses such as a touchdown reach the estimator.
    for i in range(3):
        dx[_VEL0 + i] = (x[_VEL0 + i] - x_old[_VEL0 + i]) / dt
        dx[_OMEGA0 + i] = (x[_OMEGA0 + i] - x_old[_OMEGA0 + i]) / dt
    sensors.imu_reading_into(x, dx, mount_rot, mount_pos, biases, std, noise[NOISE_IMU], out[OUT_GYRO], out[OUT_ACCEL])
    sensors.pose_reading_into(x, std, noise[NOISE_POSE], out[OUT_POS], out[OUT_ATT])
    sensors.tachometer_reading_into(x, std, noise[NOISE_TACH], out[OUT_ROTORS])
    out[OUT_POWER] = batteries.motor_power(u, x[dynamics.ROTORS], p.k_omega1, p.k_u, p.rotor_inertia)


#: A row's samples of one period, what the flight stack takes: gyro and accel (K_s) the mean of the period's
#: IMU samples (NaN without one), rotor_speeds the last tachometer sample (NaN without one), the last
#: positioning sample (K_E position, roll-pitch-yaw, its time in ns) if has_pose is 1 (the previous one's values
#: otherwise), the power module's voltage (V), current (A) and time (ns) if has_power is 1.
SAMPLES = Layout([("gyro", 3), ("accel", 3), ("rotor_speeds", 4), ("pose_position", 3), ("pose_attitude", 3),
                  ("pose_time_ns", 1), ("has_pose", 1), ("power_voltage", 1), ("power_current", 1),
                  ("power_time_ns", 1), ("has_power", 1)], size=22)

#: A row of the fleet's float array: the true state (sim.dynamics.STATE), integrate_and_sense's constants, the
#: battery (sim.battery.PACKED_STATE, PACKED_SPEC), the motor voltages held (V) and the period's SAMPLES.
ROW = Layout([("state", dynamics.STATE.size), ("consts", CONSTS.size), ("battery", batteries.PACKED_STATE.size),
              ("battery_spec", batteries.PACKED_SPEC.size), ("volts", 4), ("samples", SAMPLES.size)])
#: A row of the fleet's int64 array: simulated time and the period's end (ns); per sensor (IMU, positioning,
#: tachometer, power module) its next sampling instant (ns), its period (ns) and the next unused vector of its
#: noise block; the physics step (ns); the IMU samples of the period so far; the blocks a row stopped for
#: (bit k: sensor k's block is used up), 0 when it ran to the period's end.
SCHEDULE = Layout([("time_ns", 1), ("end_ns", 1), ("next_ns", 4), ("period_ns", 4), ("cursor", 4),
                   ("physics_step_ns", 1), ("imu_count", 1), ("starved", 1)])
#: A row of the fleet's noise array: each sensor's current block of standard normals, (NOISE_BLOCK, width).
BLOCKS = Layout([("imu", (NOISE_BLOCK, NOISE.count("imu"))), ("pose", (NOISE_BLOCK, NOISE.count("pose"))),
                 ("tachometer", (NOISE_BLOCK, NOISE.count("tachometer"))), ("power", (NOISE_BLOCK, 2))])
SENSORS = ("imu", "pose", "tachometer", "power")  # the order of SCHEDULE's per-sensor fields and BLOCKS

_STATE, _CONSTS, _BATTERY, _BATTERY_SPEC, _VOLTS, _SAMPLES = (ROW[name] for name in ROW)
#: The columns of a ROW holding the gusts (sim.gusts.GUST) its dynamics add, in its constants.
GUST_COLUMNS = slice(_CONSTS.start + _PARAMS.start + dynamics.GUST_PARAMS.start,
              _CONSTS.start + _PARAMS.start + dynamics.GUST_PARAMS.stop)
_S0 = _SAMPLES.start
_GYRO, _ACCEL, _ROTORS, _POSE_POS, _POSE_ATT = (slice(_S0 + SAMPLES[name].start, _S0 + SAMPLES[name].stop)
                                                for name in ("gyro", "accel", "rotor_speeds", "pose_position",
                                                             "pose_attitude"))
_GYRO0, _ACCEL0 = _GYRO.start, _ACCEL.start
_POSE_TIME, _HAS_POSE, _POWER_VOLTAGE, _POWER_CURRENT, _POWER_TIME, _HAS_POWER = (
    _S0 + SAMPLES.start(name) for name in ("pose_time_ns", "has_pose", "power_voltage", "power_current",
                                           "power_time_ns", "has_power"))
_BATTERY_CURRENT = _BATTERY.start + batteries.PACKED_STATE.start("current")
_BATTERY_VOLTAGE = _BATTERY.start + batteries.PACKED_STATE.start("voltage")
_TIME, _END, _NEXT, _PERIOD, _CURSOR, _PHYSICS, _IMU_COUNT, _STARVED = (SCHEDULE.start(name) for name in SCHEDULE)
_POWER = 3  # the power module's index among SENSORS
_WIDTH = tuple(BLOCKS.shapes[name][1] for name in SENSORS)
_BLOCK0 = tuple(BLOCKS.start(name) for name in SENSORS)
_NOISE_SIZE, _OUT_SIZE = NOISE.size, OUT.size
_NOISE0 = tuple(NOISE.start(name) for name in ("imu", "pose", "tachometer"))


@njit(cache=True)
def _advance_row(f, t, blocks, dt_ns, resume, sense_power, noise, out, work):
    """One row through its period (f: ROW, t: SCHEDULE, blocks: BLOCKS); see advance_packed. False when the row
    stopped for a used-up noise block (t's starved bits say which), True when it reached the period's end."""
    x, consts, volts, battery = f[_STATE], f[_CONSTS], f[_VOLTS], f[_BATTERY]
    if not resume:
        t[_END] = t[_TIME] + dt_ns
        t[_IMU_COUNT] = 0
        f[_GYRO] = np.nan
        f[_ACCEL] = np.nan
        f[_ROTORS] = np.nan
        f[_HAS_POSE] = 0.0
        f[_HAS_POWER] = 0.0
    t[_STARVED] = 0
    p = dynamics.unpack(consts[_PARAMS])
    while t[_TIME] < t[_END]:
        target = min(t[_NEXT], t[_NEXT + 1], t[_NEXT + 2], t[_END])
        imu_due, pose_due, tach_due = t[_NEXT] == target, t[_NEXT + 1] == target, t[_NEXT + 2] == target
        for k in range(3):
            if t[_NEXT + k] == target and t[_CURSOR + k] == NOISE_BLOCK:
                t[_STARVED] |= 1 << k
        if t[_STARVED]:
            return False
        for k in range(3):
            w, n0 = _WIDTH[k], _NOISE0[k]
            if t[_NEXT + k] == target:
                b0 = _BLOCK0[k] + t[_CURSOR + k] * w
                for j in range(w):
                    noise[n0 + j] = blocks[b0 + j]
                t[_CURSOR + k] += 1
            else:
                for j in range(w):
                    noise[n0 + j] = 0.0
        step_ns = target - t[_TIME]
        dt = step_ns * 1e-9
        integrate_and_sense(x, volts, p, consts, noise, dt, -(-step_ns // t[_PHYSICS]), out, work)
        batteries.discharge_packed(f[_BATTERY_SPEC], battery, out[OUT_POWER], dt)
        consts[CONSTS_BATTERY_VOLTS] = f[_BATTERY_VOLTAGE]
        t[_TIME] = target
        if imu_due:
            if t[_IMU_COUNT] == 0:
                f[_GYRO] = out[OUT_GYRO]
                f[_ACCEL] = out[OUT_ACCEL]
            else:
                for j in range(3):
                    f[_GYRO0 + j] += out[OUT_GYRO.start + j]
                    f[_ACCEL0 + j] += out[OUT_ACCEL.start + j]
            t[_IMU_COUNT] += 1
            t[_NEXT] += t[_PERIOD]
        if pose_due:
            f[_POSE_POS] = out[OUT_POS]
            f[_POSE_ATT] = out[OUT_ATT]
            f[_POSE_TIME] = target
            f[_HAS_POSE] = 1.0
            t[_NEXT + 1] += t[_PERIOD + 1]
        if tach_due:
            f[_ROTORS] = out[OUT_ROTORS]
            t[_NEXT + 2] += t[_PERIOD + 2]
    if sense_power and t[_TIME] >= t[_NEXT + _POWER]:
        if t[_CURSOR + _POWER] == NOISE_BLOCK:
            t[_STARVED] = 1 << _POWER
            return False
        b0 = _BLOCK0[_POWER] + t[_CURSOR + _POWER] * _WIDTH[_POWER]
        t[_CURSOR + _POWER] += 1
        f[_POWER_VOLTAGE] = f[_BATTERY_VOLTAGE] + POWER_NOISE[0] * blocks[b0]
        f[_POWER_CURRENT] = f[_BATTERY_CURRENT] + POWER_NOISE[1] * blocks[b0 + 1]
        f[_POWER_TIME] = t[_TIME]
        f[_HAS_POWER] = 1.0
        t[_NEXT + _POWER] += t[_PERIOD + _POWER]
    count = t[_IMU_COUNT]
    if count > 1:
        for j in range(3):
            f[_GYRO0 + j] /= count
            f[_ACCEL0 + j] /= count
    return True


@njit(cache=True)
def advance_packed(rows, dt_ns, resume, sense_power, floats, schedule, blocks):
    """Advance the rows `rows` of the fleet's arrays (ROW, SCHEDULE, BLOCKS) by dt_ns with their volts held.

    resume: go on with a period whose rows stopped for a used-up noise block (dt_ns is then ignored).
    sense_power: the power module samples at the period's end when it is due. Returns the number of rows that
    stopped for a noise block (their SCHEDULE starved bits are set; refill and resume them).
    """
    noise = np.empty(_NOISE_SIZE)
    out = np.empty(_OUT_SIZE)
    work = np.empty((WORK_ROWS, _STATE_SIZE))
    stopped = 0
    for i in range(rows.size):
        r = rows[i]
        if not _advance_row(floats[r], schedule[r], blocks[r], dt_ns, resume, sense_power, noise, out, work):
            stopped += 1
    return stopped


class FleetWorld:
    """The worlds of N vehicles, one row each (sim.world.World is a handle on one), advanced by one compiled call.

    floats (ROW), schedule (SCHEDULE) and blocks (BLOCKS) are the packed arrays, `capacity` rows of which the
    first `size` are in use; state, samples and time_ns are views of the rows in use.
    """

    def __init__(self, capacity: int = 1):
        self.size = 0
        self.floats = np.zeros((capacity, ROW.size))
        self.schedule = np.zeros((capacity, SCHEDULE.size), dtype=np.int64)
        self.blocks = np.empty((capacity, BLOCKS.size))  # its pages are touched when a block is first drawn
        self._sources: list[tuple[NoiseSource, ...]] = []  # per row, the NoiseSource of each of SENSORS
        self._rows = np.arange(0)
        self.gusts: dict[int, Gusts] = {}  # the rows flying in airflow (sim/gusts.py), by row

    @property
    def capacity(self) -> int:
        return len(self.floats)

    def add(self, state: np.ndarray, consts: np.ndarray, battery: batteries.BatteryState, battery_spec: np.ndarray,
            periods_ns: tuple[int, int, int, int], physics_step_ns: int, sources: tuple[NoiseSource, ...]) -> int:
        """A new row (its index): true state, CONSTS, battery state and PACKED_SPEC, each of SENSORS' sampling
        period (ns) and noise source; every sensor samples first one period after time 0."""
        if self.size == self.capacity:
            self._grow(2 * self.capacity)
        r = self.size
        self.floats[r] = ROW.pack(state=state, consts=consts, battery=battery, battery_spec=battery_spec,
                                  volts=np.zeros(4), samples=np.full(SAMPLES.size, np.nan))
        self.floats[r, _HAS_POSE] = self.floats[r, _HAS_POWER] = 0.0
        s = self.schedule[r]
        s[:] = 0
        s[SCHEDULE["next_ns"]] = s[SCHEDULE["period_ns"]] = periods_ns
        s[SCHEDULE["cursor"]] = NOISE_BLOCK  # used up: each block is drawn when first needed
        s[_PHYSICS] = physics_step_ns
        self._sources.append(tuple(sources))
        self.size += 1
        self._rows = np.arange(self.size)
        return r

    def _grow(self, capacity: int) -> None:
        """Room for `capacity` rows; the rows in use are copied over."""
        n = self.size
        floats, schedule = np.zeros((capacity, ROW.size)), np.zeros((capacity, SCHEDULE.size), dtype=np.int64)
        blocks = np.empty((capacity, BLOCKS.size))
        floats[:n], schedule[:n], blocks[:n] = self.floats[:n], self.schedule[:n], self.blocks[:n]
        self.floats, self.schedule, self.blocks = floats, schedule, blocks

    @property
    def state(self) -> np.ndarray:
        """True states (N, sim.dynamics.STATE), writable."""
        return self.floats[:self.size, _STATE]

    @property
    def samples(self) -> np.ndarray:
        """The last period's SAMPLES (N, SAMPLES.size)."""
        return self.floats[:self.size, _SAMPLES]

    @property
    def time_ns(self) -> np.ndarray:
        """Simulated time of each row (N,), ns."""
        return self.schedule[:self.size, _TIME]

    def advance(self, volts: np.ndarray, dt_ns: int) -> None:
        """Hold volts (N, 4), V, for dt_ns on every row; each row's samples of the period go to `samples`."""
        self.floats[:self.size, _VOLTS] = volts
        self.hold_gusts(self._rows)
        self.advance_rows(self._rows, dt_ns)

    def hold_gusts(self, rows: np.ndarray) -> None:
        """Write the gusts at each of `rows`' times into its constants, held over the coming advance (Python per
        gusty row and advance: gusts are off by default)."""
        if not self.gusts:
            return
        for r in (self.gusts if len(rows) == self.size else [int(r) for r in rows if int(r) in self.gusts]):
            self.floats[r, GUST_COLUMNS] = self.gusts[r].at(int(self.schedule[r, _TIME]))

    def advance_rows(self, rows: np.ndarray, dt_ns: int, sense_power: bool = True) -> None:
        """Advance the rows `rows` (int64 indices) by dt_ns with the volts they hold. sense_power: let the power
        module sample at the end when it is due (a lone World advancing an interval piecewise passes False
        for all but the last piece)."""
        f, s, b = self.floats, self.schedule, self.blocks
        resume = False
        while advance_packed(rows, dt_ns, resume, sense_power, f, s, b):
            rows = rows[np.flatnonzero(s[rows, _STARVED])]
            for r in rows:
                self._refill(int(r))
            resume = True

    def _refill(self, r: int) -> None:
        """Draw each used-up block row r stopped for: the next block of that sensor's Generator."""
        s = self.schedule[r]
        for k, name in enumerate(SENSORS):
            if s[_STARVED] & (1 << k):
                self._sources[r][k].fill(BLOCKS.view(self.blocks[r], name))
                s[_CURSOR + k] = 0

"""The flight stacks of a fleet as arrays, one row per vehicle, stepped by one compiled call per control period.

`FleetStack.step()` reads `inputs` (N, FLEET_INPUTS.size) and writes `volts` (N, 4): for every row the power
module's voltage limit, the estimator (started at the first pose, its innovation gate, the reset after
GATE_RESET_S), the landed -> disarm, the navigator, the prefilter and the row's controller (backstepping or mu,
CTRL_TYPE per row), or the idle voltage when armed without a mission. Each row holds all its vehicle's numbers
(the ROW layout), so a row's run does not depend on the others: a vehicle alone is a fleet of one.

Python runs per vehicle only on events, through the vehicle's `flightstack.onboard.FlightStack` handle: arming,
disarming, a mission started (its items go to the fleet's item pool), a parameter changed (the registry tells the
fleet which rows to repack), the commander's offboard target; and, flagged by the step, a landed vehicle's
registry disarmed and a mu controller's bumpless start (its least-squares solve, then the row's control).

The fleet is sized once: its arrays are never reallocated, so the views the handles give out (the flight log
binds them once) stay valid.
"""

import numpy as np
from numba import njit

from flightstack.config import CONTROL_PERIOD
from flightstack.control import backstepping, mu_onboard
from flightstack.control.step import CONFIG as CONTROL_CONFIG
from flightstack.control.step import (
    OUT,
    OUT_VOLTS,
    VOLTS_MAX,
    WORK_SIZE,
    reference_and_control,
    reference_and_mu_control,
)
from flightstack.estimation import estimator
from flightstack.estimation.estimator import BOOKS, INPUTS, STATE_SIZE, Estimate, estimator_row_step
from flightstack.navigator import ITEM, NAV, PHASES, Phase, navigator_update
from packing.layout import Layout

#: A vehicle's samples of one control period: the IMU's (K_s, the mean of the period's samples), the tachometers'
#: rotor speeds (rad/s), the pose (position m and roll, pitch, yaw rad in K_E; its variances m^2 per axis and
#: rad^2, NaN: the parameters'), whether a pose came (0/1), the power module's voltage (V) and current (A) and
#: whether they came (0/1).
FLEET_INPUTS = Layout([("gyro", 3), ("accel", 3), ("rotor_speeds", 4), ("pose_position", 3), ("pose_attitude", 3),
                       ("pose_variance", 6), ("has_pose", 1), ("power_voltage", 1), ("power_current", 1),
                       ("has_power", 1)], size=26)
IN_GYRO, IN_ACCEL, IN_ROTOR_SPEEDS = FLEET_INPUTS["gyro"], FLEET_INPUTS["accel"], FLEET_INPUTS["rotor_speeds"]
IN_POSE_POSITION, IN_POSE_ATTITUDE = FLEET_INPUTS["pose_position"], FLEET_INPUTS["pose_attitude"]
IN_POSE_VARIANCE, IN_HAS_POSE = FLEET_INPUTS["pose_variance"], FLEET_INPUTS.start("has_pose")
IN_POWER_VOLTAGE, IN_POWER_CURRENT = FLEET_INPUTS.start("power_voltage"), FLEET_INPUTS.start("power_current")
IN_HAS_POWER = FLEET_INPUTS.start("has_power")

#: The parameters the step reads directly (repacked with the rest on a change).
SETTINGS = Layout([("ctrl_type", 1), ("mot_v_idle", 1), ("mot_v_max", 1), ("wpt_radius", 1), ("wpt_lambda", 1),
                   ("wpt_yaw_tol", 1), ("lnd_speed", 1), ("lnd_detect_t", 1), ("ev_noise_md", 1)])
SETTING_PARAMS = {"ctrl_type": "CTRL_TYPE", "mot_v_idle": "MOT_V_IDLE", "mot_v_max": "MOT_V_MAX",
                  "wpt_radius": "WPT_RADIUS", "wpt_lambda": "WPT_LAMBDA", "wpt_yaw_tol": "WPT_YAW_TOL",
                  "lnd_speed": "LND_SPEED", "lnd_detect_t": "LND_DETECT_T", "ev_noise_md": "EKF_EV_NOISE_MD"}
assert tuple(SETTING_PARAMS) == tuple(SETTINGS)
#: Armed (0/1), flying a mission (0/1: the navigator runs), stepped at least once (0/1), the power module's last
#: voltage (V) and current (A) (NaN: none yet).
STATUS = Layout([("armed", 1), ("navigating", 1), ("stepped", 1), ("battery_voltage", 1), ("battery_current", 1)])

#: One vehicle's row: the estimator's filters, books, inputs, this step's sample, estimate, config and temporaries
#: (estimator.WORK); the control
#: config (CONTROL_CONFIG), the cascades' memory, the prefilter's state (3, 4), the navigator's target (x, y, z m,
#: yaw rad), the control output (OUT) and the cascades' scratch; the mu controllers' config, state and whether they have started; the
#: navigator (NAV), the settings and the status.
ROW = Layout([("est_buffer", STATE_SIZE), ("est_books", BOOKS.size), ("est_inputs", INPUTS.size),
              ("est_sample", INPUTS.size), ("est_out", (len(Estimate._fields), 3)), ("est_config", estimator.CONFIG.size),
              ("est_work", estimator.WORK.size),
              ("control", CONTROL_CONFIG.size), ("memory", backstepping.MEMORY.size), ("prefilter", (3, 4)),
              ("target", 4), ("out", OUT.size), ("control_work", WORK_SIZE), ("mu_config", mu_onboard.CONFIG.size),
              ("mu_state", mu_onboard.STATE.size), ("mu_started", 1), ("nav", NAV.size), ("settings", SETTINGS.size),
              ("status", STATUS.size)])
_EST_BUFFER, _EST_BOOKS, _EST_INPUTS, _EST_SAMPLE = (ROW[n] for n in ("est_buffer", "est_books", "est_inputs",
                                                                      "est_sample"))
_EST_OUT, _EST_CONFIG, _CONTROL, _MEMORY = ROW["est_out"], ROW["est_config"], ROW["control"], ROW["memory"]
_EST_WORK, _CONTROL_WORK = ROW["est_work"], ROW["control_work"]
_EST_OUT_SHAPE, _PREFILTER_SHAPE = ROW.shapes["est_out"], ROW.shapes["prefilter"]
_PREFILTER, _TARGET, _OUT, _NAV = ROW["prefilter"], ROW["target"], ROW["out"], ROW["nav"]
_MU_CONFIG, _MU_STATE, _MU_STARTED = ROW["mu_config"], ROW["mu_state"], ROW.start("mu_started")
_SETTINGS, _STATUS = ROW["settings"], ROW["status"]
_VOLTS_MAX = _CONTROL.start + VOLTS_MAX
_S_CTRL_TYPE, _S_V_IDLE, _S_V_MAX, _S_RADIUS, _S_LAMBDA, _S_YAW_TOL, _S_LND_SPEED, _S_LND_T, _S_EV_NOISE_MD = (
    _SETTINGS.start + SETTINGS.start(name) for name in SETTINGS)
_ARMED, _NAVIGATING, _STEPPED, _BATTERY_VOLTAGE, _BATTERY_CURRENT = (_STATUS.start + STATUS.start(name)
                                                                     for name in STATUS)
_SPEED_REF, _SPEED_REF_RATE = (_MEMORY.start + backstepping.MEMORY.start(n) for n in ("speed_ref", "speed_ref_rate"))
_NAV_PHASE, _NAV_TARGET, _NAV_TARGET_YAW = (_NAV.start + NAV.start(n) for n in ("phase", "target", "target_yaw"))
_LANDED = float(PHASES.index(Phase.LANDED))
_S_GYRO, _S_ACCEL = INPUTS["gyro"], INPUTS["accel"]
_S_POSE, _S_VARIANCE = INPUTS.span("pose_position", "pose_attitude"), INPUTS.span("position_variance",
                                                                                 "attitude_variance")
_IN_POSE = FLEET_INPUTS.span("pose_position", "pose_attitude")
_EST_POSITION, _EST_ATTITUDE, _EST_VELOCITY = (Estimate._fields.index(n) for n in ("position", "attitude", "velocity"))
#: Bits of a row's event (`FleetStack.events`): the vehicle landed and disarmed; its mu controllers need their
#: bumpless start before this step's control can run.
EVENT_DISARMED, EVENT_MU_START = 1, 2


@njit(cache=True)
def _control(u, row, dt):
    """The prefilter and the row's controller; the motor voltages go to the row's OUT."""
    est = row[_EST_OUT].reshape(_EST_OUT_SHAPE)
    pf = row[_PREFILTER].reshape(_PREFILTER_SHAPE)
    if row[_S_CTRL_TYPE] == 1.0:
        reference_and_mu_control(est, u[IN_ROTOR_SPEEDS], pf, row[_TARGET], row[_MEMORY], row[_MU_STATE],
                                 row[_MU_CONFIG], row[_CONTROL], row[_OUT], dt)
    else:
        reference_and_control(est, u[IN_ROTOR_SPEEDS], pf, row[_TARGET], row[_MEMORY], row[_CONTROL], row[_OUT],
                              dt, row[_CONTROL_WORK])


@njit(cache=True)
def row_sense(u, volts, row):
    """The first phase of a row's step: the power module's voltage limit, the estimator and the landed -> disarm.
    Returns (the row's EVENT_* bits, whether the navigator and the controller run this step); when they do not,
    volts (V) is set: 0 disarmed or without an estimate, the idle voltage armed without a mission."""
    if u[IN_HAS_POWER] == 1.0:
        voltage = u[IN_POWER_VOLTAGE]
        row[_BATTERY_VOLTAGE], row[_BATTERY_CURRENT] = voltage, u[IN_POWER_CURRENT]
        limit = row[_S_V_MAX]
        row[_VOLTS_MAX] = voltage if voltage < limit else limit
    row[_STEPPED] = 1.0
    sample = row[_EST_SAMPLE]
    sample[_S_GYRO] = u[IN_GYRO]
    sample[_S_ACCEL] = u[IN_ACCEL]
    has_pose = u[IN_HAS_POSE] == 1.0
    if has_pose:
        sample[_S_POSE] = u[_IN_POSE]
        if row[_S_EV_NOISE_MD] == 1.0:
            sample[_S_VARIANCE] = np.nan
        else:
            sample[_S_VARIANCE] = u[IN_POSE_VARIANCE]
    est = row[_EST_OUT].reshape(_EST_OUT_SHAPE)
    ready = estimator_row_step(row[_EST_BUFFER], row[_EST_BOOKS], row[_EST_INPUTS], sample, has_pose,
                               row[_EST_CONFIG], est, row[_EST_WORK])
    events = 0
    if row[_ARMED] == 1.0 and row[_NAVIGATING] == 1.0 and row[_NAV_PHASE] == _LANDED:
        row[_ARMED] = row[_NAVIGATING] = row[_MU_STARTED] = 0.0
        row[_SPEED_REF:_SPEED_REF + 4] = np.nan
        row[_SPEED_REF_RATE:_SPEED_REF_RATE + 4] = 0.0
        events |= EVENT_DISARMED
    if row[_ARMED] == 0.0 or not ready:
        volts[:] = 0.0
        return events, False
    if row[_NAVIGATING] == 0.0:
        volts[:] = row[_S_V_IDLE]
        return events, False
    return events, True


@njit(cache=True)
def row_navigate(row, pool, dt):
    """The second phase: the navigator one step on the estimate, its target to the row's."""
    est = row[_EST_OUT].reshape(_EST_OUT_SHAPE)
    navigator_update(row[_NAV], pool, est[_EST_POSITION], est[_EST_ATTITUDE, 2], est[_EST_VELOCITY], dt,
                     row[_S_RADIUS], row[_S_LAMBDA], row[_S_YAW_TOL], row[_S_LND_SPEED], row[_S_LND_T])
    target = row[_TARGET]
    target[:3] = row[_NAV_TARGET:_NAV_TARGET + 3]
    target[3] = row[_NAV_TARGET_YAW]


@njit(cache=True)
def row_control(u, volts, row, dt):
    """The third phase: the prefilter and the row's controller; the motor voltages (V) to volts."""
    _control(u, row, dt)
    volts[:] = row[_OUT][OUT_VOLTS]


@njit(cache=True)
def _row_step(u, volts, row, pool, dt):
    """One control period of one vehicle: inputs u (FLEET_INPUTS), motor voltages to volts (V), its ROW and the
    fleet's item pool. Returns the row's EVENT_* bits."""
    events, flying = row_sense(u, volts, row)
    if not flying:
        return events
    row_navigate(row, pool, dt)
    if row[_S_CTRL_TYPE] == 1.0 and row[_MU_STARTED] == 0.0:
        return events | EVENT_MU_START
    row_control(u, volts, row, dt)
    return events


@njit(cache=True)
def _fleet_step(indices, inputs, volts, rows, pool, events, dt):
    """_row_step for the rows `indices`; returns how many raised an event."""
    raised = 0
    for i in indices:
        events[i] = _row_step(inputs[i], volts[i], rows[i], pool, dt)
        raised += events[i] != 0
    return raised



@njit(cache=True)
def _fleet_control(indices, inputs, volts, rows, dt):
    """The control of the rows `indices` (their estimator and navigator have run this step)."""
    for i in indices:
        row_control(inputs[i], volts[i], rows[i], dt)


class FleetStack:
    """The flight stacks of up to `size` vehicles: `flightstack.onboard.FlightStack(registry, fleet)` adds one
    and is its handle."""

    def __init__(self, size: int):
        self.dt = CONTROL_PERIOD
        self.inputs = np.zeros((size, FLEET_INPUTS.size))  # this period's samples, FLEET_INPUTS per row
        self.inputs[:, IN_POSE_VARIANCE] = np.nan
        self.volts = np.zeros((size, 4))  # V, motors 1..4: the step's output
        self.rows = np.zeros((size, ROW.size))  # every vehicle's numbers, ROW per row
        self.rows[:, _BATTERY_VOLTAGE:_BATTERY_CURRENT + 1] = np.nan
        self.events = np.zeros(size, dtype=np.int64)  # the last step's EVENT_* bits per row
        self.stacks: list = []  # the FlightStack handles, by row
        self.pool = np.zeros((64, ITEM.size))  # every row's mission items (ITEM), each row in its own block
        self._pool_used = 0
        self._blocks: list[tuple[int, int]] = []  # per row: (first pool row, rows reserved) of its block
        self._indices = np.zeros(0, dtype=np.int64)
        self.dirty: set[int] = set()  # rows whose parameters changed since they were packed (mark_dirty)

    @property
    def size(self) -> int:
        """Vehicles added so far."""
        return len(self.stacks)

    def attach(self, stack) -> int:
        """Register a handle (FlightStack's constructor calls this): its row."""
        row = len(self.stacks)
        if row >= len(self.rows):
            raise ValueError(f"the fleet holds {len(self.rows)} vehicles")
        self.stacks.append(stack)
        self._blocks.append((0, 0))
        self._indices = np.arange(row + 1)
        return row

    def row_views(self, row: int) -> dict[str, np.ndarray]:
        """The named fields of a row (views, in their shapes)."""
        return ROW.views(self.rows[row])

    def mark_dirty(self, row: int) -> None:
        """The row's parameters changed: it is repacked before the next step."""
        self.dirty.add(row)

    def place_items(self, row: int, items: np.ndarray) -> int:
        """Write a row's mission items (ITEM rows) to the pool: the pool row they start at."""
        first, reserved = self._blocks[row]
        if len(items) > reserved:
            reserved = max(16, 1 << (len(items) - 1).bit_length())
            first = self._pool_used
            self._pool_used += reserved
            if self._pool_used > len(self.pool):
                grown = np.zeros((max(2 * len(self.pool), self._pool_used), ITEM.size))
                grown[:len(self.pool)] = self.pool
                self.pool = grown
                for stack in self.stacks:
                    stack.pool_moved(grown)
            self._blocks[row] = (first, reserved)
        self.pool[first:first + len(items)] = items
        return first

    def step(self, indices: np.ndarray | None = None) -> None:
        """One control period for every vehicle (or the rows `indices`): inputs in, volts out."""
        if self.dirty:
            for row in sorted(self.dirty):
                self.stacks[row].repack()
        indices = self._indices if indices is None else indices
        if _fleet_step(indices, self.inputs, self.volts, self.rows, self.pool, self.events, self.dt):
            self._handle_events(indices)

    def _handle_events(self, indices: np.ndarray) -> None:
        raised = indices[self.events[indices] != 0]
        starting = []
        for row in raised:
            stack = self.stacks[row]
            if self.events[row] & EVENT_DISARMED:
                stack.params.armed = False
            if self.events[row] & EVENT_MU_START:
                stack.mu.start(stack.estimator.out, stack.prefilter.state)
                starting.append(row)
        if starting:
            _fleet_control(np.array(starting, dtype=np.int64), self.inputs, self.volts, self.rows, self.dt)

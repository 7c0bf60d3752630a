"""The state estimator of Fig. 2.2: EKF1 -> body rates and angular acceleration -> a_t -> EKF2.

Each 10 ms step: predict both filters with the previous step's inputs (2.58), update with a positioning
sample when one arrived (the positioning system runs at its own rate), then form the outputs that the
controller needs (Table 2.3): eta, eta_dot, xi, xi_dot, plus the biases.

The compiled step works in place on the filter arrays held by `StateEstimator` (one call per step, nothing
allocated: its temporaries live in a WORK array the caller holds).
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from flightstack.estimation.accel_transform import transformed_acceleration
from flightstack.estimation.differentiator import differentiator_step
from flightstack.estimation.ekf import X1, X2, ekf1_predict, ekf2_predict, update_position_block, within_gate
from frames.rotations import rot_body_to_world_into
from packing.layout import Layout


class EstimatorConfig(NamedTuple):
    """Noise standard deviations (physical units, see flightstack/params.py) and the step."""

    dt: float  # s
    gyro_nsd: float
    gyro_bias_nsd: float
    att_msd: float
    acc_nsd_xy: float
    acc_nsd_z: float
    acc_bias_nsd: float
    vel_nsd: float
    pos_msd: float
    lipschitz: float
    pose_gate: float  # standard deviations of the innovation beyond which a pose is not fused
    pose_gate_min: float  # m: a position innovation below this is never rejected


_N_CONFIG = len(EstimatorConfig._fields)


@njit(cache=True)
def _unpack(packed):
    return EstimatorConfig(*to_fixed_tuple(packed, _N_CONFIG))


class Estimate(NamedTuple):
    attitude: np.ndarray  # eta, rad (yaw continuous, not wrapped)
    attitude_rate: np.ndarray  # eta_dot, rad/s
    omega: np.ndarray  # omega_e in K_h, rad/s
    beta: np.ndarray  # angular acceleration in K_h, rad/s^2
    position: np.ndarray  # xi, m
    velocity: np.ndarray  # xi_dot in K_E, m/s
    velocity_body: np.ndarray  # v in K_h, m/s
    gyro_bias: np.ndarray  # K_s, rad/s
    accel_bias: np.ndarray  # K_s, m/s^2
    accel_t: np.ndarray  # a_t, m/s^2


#: The estimator's state buffer (what the compiled step receives): EstimatorState's fields in order.
STATE = Layout([("x1", X1.size), ("p1", (X1.size, X1.size)), ("x2", X2.size), ("p2", (X2.size, X2.size)), ("red", (3, 2)), ("gyro", 3), ("accel_t", 3),
                ("omega", 3), ("innovation1", 3), ("innovation2", 3)], size=153)
STATE_SIZE = STATE.size
_X1, _P1, _X2, _P2, _RED, _GYRO, _ACCEL_T, _OMEGA, _INNOVATION1, _INNOVATION2 = (STATE[name] for name in STATE)
_P1_SHAPE, _P2_SHAPE, _RED_SHAPE = STATE.shapes["p1"], STATE.shapes["p2"], STATE.shapes["red"]
_X1_ATTITUDE, _X1_GYRO_BIAS = X1["attitude"], X1["gyro_bias"]
_X2_VELOCITY, _X2_ACCEL_BIAS, _X2_POSITION = X2["velocity"], X2["accel_bias"], X2["position"]
_X1_ATTITUDE_AT, _X2_POSITION_AT = _X1_ATTITUDE.start, _X2_POSITION.start  # the blocks a pose updates


class EstimatorState(NamedTuple):
    """Both filters, the differentiator, the inputs held for the next prediction and the last step's
    innovations: named views into one flat buffer (`buffer`, the STATE layout), which is what the compiled
    step receives."""

    buffer: np.ndarray
    x1: np.ndarray  # eta (rad), gyro bias in K_s (rad/s)
    p1: np.ndarray  # 6 x 6
    x2: np.ndarray  # v in K_h (m/s), accel bias in K_s (m/s^2), xi in K_E (m)
    p2: np.ndarray  # 9 x 9
    red: np.ndarray  # differentiator state (3, 2)
    gyro: np.ndarray  # last gyro sample (K_s); NaN before the first step
    accel_t: np.ndarray  # last a_t (K_h)
    omega: np.ndarray  # last omega_e (K_h)
    innovation1: np.ndarray  # EKF1's innovation of this step's pose update (rad); NaN: no pose this step
    innovation2: np.ndarray  # EKF2's (m); NaN: no pose this step


assert EstimatorState._fields[1:] == tuple(STATE)


@njit(cache=True)
def _views(b):
    """(x1, p1, x2, p2, red, gyro, accel_t, omega, innovation1, innovation2) views of a state buffer."""
    return (b[_X1], b[_P1].reshape(_P1_SHAPE), b[_X2], b[_P2].reshape(_P2_SHAPE), b[_RED].reshape(_RED_SHAPE),
            b[_GYRO], b[_ACCEL_T], b[_OMEGA], b[_INNOVATION1], b[_INNOVATION2])


def state_views(buffer: np.ndarray) -> EstimatorState:
    return EstimatorState(buffer, *_views(buffer))


@njit(cache=True)
def _start(buffer, position, attitude, p0_variance):
    """The filters started at a first positioning sample, at rest, with zero biases; p0_variance: the initial
    variances of attitude, gyro bias, velocity, accel bias and position."""
    buffer[:] = 0.0
    x1, p1, x2, p2, red, gyro, _, _, innovation1, innovation2 = _views(buffer)
    x1[_X1_ATTITUDE] = attitude
    x2[_X2_POSITION] = position
    for k in range(3):
        p1[k, k] = p0_variance[0]
        p1[3 + k, 3 + k] = p0_variance[1]
        p2[k, k] = p0_variance[2]
        p2[3 + k, 3 + k] = p0_variance[3]
        p2[6 + k, 6 + k] = p0_variance[4]
    red[:, :] = np.nan
    gyro[:] = np.nan
    innovation1[:] = np.nan
    innovation2[:] = np.nan


#: The sensor input vector: gyro (K_s), accelerometer (K_s), pose position, pose attitude, then the pose's
#: variances (position m^2 per K_E axis, roll, pitch, yaw rad^2), NaN where the parameters' apply.
INPUTS = Layout([("gyro", 3), ("accel", 3), ("pose_position", 3), ("pose_attitude", 3), ("position_variance", 3),
                 ("attitude_variance", 3)], size=18)
INPUT_SIZE = INPUTS.size
_IN_GYRO, _IN_ACCEL, _IN_POSE_POS, _IN_POSE_ATT, _IN_POS_VAR, _IN_ATT_VAR = (INPUTS[name] for name in INPUTS)
_IN_POSE_VARIANCE = INPUTS.span("position_variance", "attitude_variance")
#: estimator_step's config: the packed EstimatorConfig, then the IMU mounting A_s and p_s (m); then (for
#: estimator_row_step) the initial variances of attitude (rad^2), gyro bias, velocity, accel bias, position (m^2).
CONFIG = Layout([("config", _N_CONFIG), ("mount_rot", (3, 3)), ("mount_pos", 3), ("p0_variance", 5)])
_CONFIG, _MOUNT_ROT, _MOUNT_POS, _P0_VARIANCE = (CONFIG[name] for name in CONFIG)
_MOUNT_ROT_SHAPE = CONFIG.shapes["mount_rot"]
#: The estimate rows estimator_step writes to its out (10, 3), in the order of `Estimate`.
(_OUT_ATTITUDE, _OUT_ATTITUDE_RATE, _OUT_OMEGA, _OUT_BETA, _OUT_POSITION, _OUT_VELOCITY, _OUT_VELOCITY_BODY,
 _OUT_GYRO_BIAS, _OUT_ACCEL_BIAS, _OUT_ACCEL_T) = (Estimate._fields.index(name) for name in (
    "attitude", "attitude_rate", "omega", "beta", "position", "velocity", "velocity_body", "gyro_bias", "accel_bias",
    "accel_t"))
#: Bits of estimator_step's result: the pose's attitude, its position was outside the gate and not fused.
REJECTED_ATTITUDE, REJECTED_POSITION = 1, 2
#: A filter whose pose updates have all been rejected this long (s) resets that part of its state to the pose
#: (PX4 resets to external vision once its fusion has timed out).
GATE_RESET_S = 1.0


#: The step's temporaries (overwritten by every step): the filters' (ekf's work), R_t (3, 3), the accelerometer
#: noise per sensor axis, the pose's resolved variances (attitude rad^2, position m^2).
WORK = Layout([("ekf", 27), ("rot", 9), ("acc_nsd", 3), ("att_var", 3), ("pos_var", 3)])
_W_EKF, _W_ROT, _W_ACC_NSD, _W_ATT_VAR, _W_POS_VAR = (WORK[name] for name in WORK)


@njit(cache=True)
def _resolve_variances(out, given, default):
    """out <- given, its NaN entries replaced by default."""
    for k in range(3):
        out[k] = default if np.isnan(given[k]) else given[k]


@njit(cache=True)
def estimator_step(buffer, inputs, has_pose, config, out, work):
    """One step of Fig. 2.2 on the state buffer (updated in place, innovations included); the estimate goes
    to out (10, 3), rows in the order of `Estimate`. config: packed EstimatorConfig, then A_s (9) and p_s (3);
    work: the WORK layout (temporaries). A pose part outside the innovation gate is not fused (its innovation is
    still recorded); returns the REJECTED_* bits of this step."""
    c = _unpack(config[_CONFIG])
    mount_rot = config[_MOUNT_ROT].reshape(_MOUNT_ROT_SHAPE)
    mount_pos = config[_MOUNT_POS]
    gyro, accel, pose_pos, pose_att = inputs[_IN_GYRO], inputs[_IN_ACCEL], inputs[_IN_POSE_POS], inputs[_IN_POSE_ATT]
    x1, p1, x2, p2, red, s_gyro, s_accel_t, s_omega, innovation1, innovation2 = _views(buffer)
    ekf_work, rot = work[_W_EKF], work[_W_ROT].reshape(3, 3)
    rejected = 0
    if not np.isnan(s_gyro[0]):
        rot_body_to_world_into(rot, x1[0], x1[1], x1[2])  # R_t before EKF1's prediction
        ekf1_predict(x1, p1, s_gyro, mount_rot, c.dt, c.gyro_nsd, c.gyro_bias_nsd, ekf_work)
        acc_nsd = work[_W_ACC_NSD]
        acc_nsd[0], acc_nsd[1], acc_nsd[2] = c.acc_nsd_xy, c.acc_nsd_xy, c.acc_nsd_z
        ekf2_predict(x2, p2, s_accel_t, s_omega, rot, mount_rot, c.dt, acc_nsd, c.acc_bias_nsd, c.vel_nsd, ekf_work)
    if has_pose:
        att_var, pos_var = work[_W_ATT_VAR], work[_W_POS_VAR]
        _resolve_variances(att_var, inputs[_IN_ATT_VAR], c.att_msd**2)
        _resolve_variances(pos_var, inputs[_IN_POS_VAR], c.pos_msd**2)
        if within_gate(x1, p1, pose_att, _X1_ATTITUDE_AT, att_var, True, c.pose_gate, 0.0):
            update_position_block(x1, p1, pose_att, _X1_ATTITUDE_AT, att_var, True, innovation1, ekf_work)
        else:
            for k in range(3):
                innovation1[k] = pose_att[k] - x1[_X1_ATTITUDE_AT + k]
            rejected |= REJECTED_ATTITUDE
        if within_gate(x2, p2, pose_pos, _X2_POSITION_AT, pos_var, False, c.pose_gate, c.pose_gate_min):
            update_position_block(x2, p2, pose_pos, _X2_POSITION_AT, pos_var, False, innovation2, ekf_work)
        else:
            for k in range(3):
                innovation2[k] = pose_pos[k] - x2[_X2_POSITION_AT + k]
            rejected |= REJECTED_POSITION
    else:
        innovation1[:] = np.nan
        innovation2[:] = np.nan

    b0, b1, b2 = gyro[0] - x1[3], gyro[1] - x1[4], gyro[2] - x1[5]
    for i in range(3):  # omega = A_s (gyro - bias)
        s_omega[i] = mount_rot[i, 0] * b0 + mount_rot[i, 1] * b1 + mount_rot[i, 2] * b2
    differentiator_step(red, s_omega, c.lipschitz, c.dt)
    rot_body_to_world_into(rot, x1[0], x1[1], x1[2])
    transformed_acceleration(accel, s_omega, red[:, 1], rot, mount_rot, mount_pos, s_accel_t)
    s_gyro[:] = gyro

    w0, w1, w2 = s_omega[0], s_omega[1], s_omega[2]
    sf, cf = math.sin(x1[0]), math.cos(x1[0])
    ct, tt = math.cos(x1[1]), math.tan(x1[1])
    rate = out[_OUT_ATTITUDE_RATE]  # eta_dot = R_r^-1 omega, (2.4)
    rate[0] = w0 + sf * tt * w1 + cf * tt * w2
    rate[1] = cf * w1 - sf * w2
    rate[2] = sf / ct * w1 + cf / ct * w2
    velocity = out[_OUT_VELOCITY]  # R_t v
    for i in range(3):
        velocity[i] = rot[i, 0] * x2[0] + rot[i, 1] * x2[1] + rot[i, 2] * x2[2]
    out[_OUT_ATTITUDE] = x1[_X1_ATTITUDE]
    out[_OUT_OMEGA] = s_omega
    out[_OUT_BETA] = red[:, 1]
    out[_OUT_POSITION] = x2[_X2_POSITION]
    out[_OUT_VELOCITY_BODY] = x2[_X2_VELOCITY]
    out[_OUT_GYRO_BIAS] = x1[_X1_GYRO_BIAS]
    out[_OUT_ACCEL_BIAS] = x2[_X2_ACCEL_BIAS]
    out[_OUT_ACCEL_T] = s_accel_t
    return rejected


#: What estimator_row_step keeps besides the filters: whether they have started, the time (s) since the attitude
#: and the position last fused a pose, and the count of poses of which a part was outside the innovation gate.
BOOKS = Layout([("started", 1), ("unfused_s", 2), ("rejected_poses", 1)], size=4)
_STARTED, _UNFUSED_S, _REJECTED_POSES = BOOKS.start("started"), BOOKS["unfused_s"], BOOKS.start("rejected_poses")
_UNFUSED_ATTITUDE, _UNFUSED_POSITION = _UNFUSED_S.start, _UNFUSED_S.start + 1


@njit(cache=True)
def estimator_row_step(buffer, books, inputs, sample, has_pose, config, out, work):
    """One step of one vehicle's estimator: started at the first positioning sample, then estimator_step on
    `sample` (the INPUTS layout, pose variances resolved: NaN the parameters'), copied to `inputs`; a filter part
    whose poses have all been rejected for GATE_RESET_S resets to the pose. books: the BOOKS layout; work: the
    WORK layout. Returns whether an estimate exists."""
    if books[_STARTED] == 0.0:
        if not has_pose:
            return False
        _start(buffer, sample[_IN_POSE_POS], sample[_IN_POSE_ATT], config[_P0_VARIANCE])
        books[_STARTED] = 1.0
    inputs[_IN_GYRO] = sample[_IN_GYRO]
    inputs[_IN_ACCEL] = sample[_IN_ACCEL]
    if has_pose:
        inputs[_IN_POSE_POS] = sample[_IN_POSE_POS]
        inputs[_IN_POSE_ATT] = sample[_IN_POSE_ATT]
        inputs[_IN_POSE_VARIANCE] = sample[_IN_POSE_VARIANCE]
    rejected = estimator_step(buffer, inputs, has_pose, config, out, work)
    dt = _unpack(config[_CONFIG]).dt
    books[_UNFUSED_ATTITUDE] += dt
    books[_UNFUSED_POSITION] += dt
    if has_pose:
        if rejected != 0:
            books[_REJECTED_POSES] += 1.0
        if not rejected & REJECTED_ATTITUDE:
            books[_UNFUSED_ATTITUDE] = 0.0
        elif books[_UNFUSED_ATTITUDE] > GATE_RESET_S:
            _reset_to_pose(buffer, 0, inputs[_IN_POSE_ATT], config[_P0_VARIANCE], out)
            books[_UNFUSED_ATTITUDE] = 0.0
        if not rejected & REJECTED_POSITION:
            books[_UNFUSED_POSITION] = 0.0
        elif books[_UNFUSED_POSITION] > GATE_RESET_S:
            _reset_to_pose(buffer, 1, inputs[_IN_POSE_POS], config[_P0_VARIANCE], out)
            books[_UNFUSED_POSITION] = 0.0
    return True


@njit(cache=True)
def _reset_to_pose(buffer, part, pose, p0_variance, out):
    """Attitude (part 0) or position (part 1) set to the pose's, uncorrelated, at its initial variance."""
    x1, p1, x2, p2 = _views(buffer)[:4]
    if part == 0:
        x, p, at, variance, row = x1, p1, _X1_ATTITUDE_AT, p0_variance[0], _OUT_ATTITUDE
    else:
        x, p, at, variance, row = x2, p2, _X2_POSITION_AT, p0_variance[4], _OUT_POSITION
    x[at], x[at + 1] = pose[0], pose[1]
    if part == 0:
        x[2] += (pose[2] - x[2] + np.pi) % (2.0 * np.pi) - np.pi  # the estimate's yaw is continuous
    else:
        x[at + 2] = pose[2]
    p[at:at + 3, :] = 0.0
    p[:, at:at + 3] = 0.0
    for k in range(3):
        p[at + k, at + k] = variance
    out[row] = x[at:at + 3]


class StateEstimator:
    """One vehicle's estimator: handles on its arrays (its own, or a fleet's row); starts at the first
    positioning sample."""

    def __init__(self, config: EstimatorConfig, mount_rot: np.ndarray, mount_pos: np.ndarray,
                 p0: tuple[float, float, float, float, float], arrays: dict[str, np.ndarray] | None = None):
        """p0: initial stds (EKF1_P0_ATT, EKF1_P0_GB, EKF2_P0_VEL, EKF2_P0_AB, EKF2_P0_POS). arrays: views to
        work in, by name: buffer (STATE), books (BOOKS), inputs (INPUTS), out (10, 3), packed (CONFIG), work
        (WORK); default its own."""
        if arrays is None:
            arrays = {"buffer": np.zeros(STATE_SIZE), "books": np.zeros(BOOKS.size), "inputs": np.zeros(INPUT_SIZE),
                      "out": np.zeros((len(Estimate._fields), 3)), "packed": np.zeros(CONFIG.size),
                      "work": np.zeros(WORK.size)}
        self._buffer, self._books, self._work = arrays["buffer"], arrays["books"], arrays["work"]
        self.inputs = arrays["inputs"]  # this step's samples (INPUTS layout); the pose part when one came
        self.out = arrays["out"]
        self._packed = arrays["packed"]
        self._sample = np.zeros(INPUT_SIZE)
        self._state: EstimatorState | None = None
        self.configure(config, mount_rot, mount_pos, p0)

    def configure(self, config: EstimatorConfig, mount_rot: np.ndarray, mount_pos: np.ndarray,
                  p0: tuple[float, float, float, float, float] | None = None) -> None:
        self.config = config
        self.mount_rot = np.asarray(mount_rot, dtype=float)  # A_s
        self.mount_pos = np.asarray(mount_pos, dtype=float)  # p_s, m
        if p0 is not None:
            self._p0 = p0
        self._packed[:] = CONFIG.pack(config=np.array(config, dtype=float), mount_rot=mount_rot, mount_pos=mount_pos,
                                      p0_variance=[std**2 for std in self._p0])

    @property
    def state(self) -> EstimatorState | None:
        """Named views of the filters' buffer; None before the first positioning sample."""
        if self._state is None and self._books[_STARTED] == 1.0:
            self._state = state_views(self._buffer)
        return self._state

    @property
    def rejected_poses(self) -> int:
        """Poses of which a part was outside the innovation gate."""
        return int(self._books[_REJECTED_POSES])

    @property
    def ready(self) -> bool:
        return bool(self._books[_STARTED] == 1.0)

    @property
    def estimate(self) -> Estimate | None:
        """A snapshot of the latest estimate (copies: safe to keep)."""
        return Estimate(*self.out.copy()) if self.ready else None

    def step(self, gyro, accel, pose_position=None, pose_attitude=None, pose_variance=None) -> bool:
        """Run one step; returns whether an estimate exists (after the first positioning sample). pose_variance:
        the pose's (6,) variances (INPUT_SIZE layout), NaN where unknown; None: EKF1_ATT_MSD and EKF2_POS_MSD."""
        has_pose = pose_position is not None
        u = self._sample
        u[_IN_GYRO] = gyro
        u[_IN_ACCEL] = accel
        if has_pose:
            u[_IN_POSE_POS] = pose_position
            u[_IN_POSE_ATT] = pose_attitude
            u[_IN_POSE_VARIANCE] = np.nan if pose_variance is None else pose_variance
        return estimator_row_step(self._buffer, self._books, self.inputs, u, has_pose, self._packed, self.out,
                                  self._work)

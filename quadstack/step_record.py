"""The step record: what one control step of a lockstep vehicle leaves behind, declared once.

Every field has its name, shape, unit and frame here (`STEP_RECORD`, a logs.step_schema.StepSchema). From it
come the shared-memory row the flight log copies each step (logs/row_ring.py), the flight log's per-step
and sampled topics (logs/row_encoder.py, the contract being logs/topics.py) and the in-memory record of
metrics and plots (quadstack/recorder.py). This module is the one place that knows both the world's and the
flight stack's arrays (`gathered_views`) and what a row says of the navigator (`row_state`).

Frames: K_E world (ENU, m), K_h body (FLU), K_s the IMU's axes. A row's numbers are valid from the first
step with an estimate (the estimator starts at the first positioning sample); the cascades' columns when
`state` >= 2, the pose's when `pose_time_ns` >= 0, the power module's when `power_time_ns` >= 0.
"""

import numpy as np
import orjson

from flightstack.estimation.estimator import INPUTS, Estimate
from flightstack.navigator import Phase
from flightstack.onboard import OUT
from frames.constants import NS
from frames.rotations import eulers_from_quats, quats_from_eulers
from logs import topics
from logs.step_schema import Array, Choice, Column, Nullable, Number, StepSchema, Text, Topic
from sim import dynamics

PHASES = tuple(Phase)
#: The estimate rows ESTIMATE holds, in its order.
ESTIMATE_FIELDS = ("position", "velocity", "attitude", "omega", "gyro_bias", "accel_bias")
_ESTIMATE_FRAMES = {"position": "K_E", "velocity": "K_E", "attitude": "K_E", "omega": "K_h", "gyro_bias": "K_s",
                    "accel_bias": "K_s"}
_ESTIMATE_UNITS = {"position": "m", "velocity": "m/s", "attitude": "rad", "omega": "rad/s", "gyro_bias": "rad/s",
                   "accel_bias": "m/s^2"}
_TRUTH_UNITS = {"position": ("m", "K_E"), "velocity": ("m/s", "K_E"), "quaternion": ("1", "K_h in K_E, (w, x, y, z)"),
                "omega": ("rad/s", "K_h"), "rotor_speeds": ("rad/s", "motors 1..4")}
_OUT_UNITS = {"volts": ("V", "motors 1..4"), "lift": ("N", "K_h"), "torque": ("N m", "K_h"),
              "attitude_ref": ("rad", "K_E"), "clips": ("1", "")}

HANDED = (
    Column("time_ns", 1, "ns", "", "simulated time at the end of the step", integer=True),
    Column("state", 1, "1", "", "0 disarmed, 1 armed and idling (no navigator), 2 + PHASES.index(phase): the "
           "cascades ran", integer=True),
    Column("active_tag", 1, "1", "", "tag of the navigator item being flown to; -1: none", integer=True),
    Column("active_waypoint", 1, "1", "", "index among the mission's waypoints of the one being flown to; -1: "
           "none", integer=True),
    Column("pose_time_ns", 1, "ns", "", "time of the pose fed this step; -1: none", integer=True),
    Column("pose_external", 1, "1", "", "1: that pose came over MAVLink", integer=True),
    Column("power_time_ns", 1, "ns", "", "time of the power-module sample fed this step; -1: none", integer=True),
    Column("battery_voltage", 1, "V", "", "that sample's battery voltage"),
    Column("battery_current", 1, "A", "", "that sample's battery current"),
)
#: Gathered from the arrays `gathered_views` binds, in this order.
GATHERED = (
    *(Column(f"truth_{name}", dynamics.STATE.shapes[name], *_TRUTH_UNITS[name], f"SIMULATION TRUTH: World.state's "
             f"{name}") for name in dynamics.STATE),
    Column("ekf1_attitude", 3, "rad", "K_E", "EKF1's eta (roll, pitch, yaw)"),
    Column("ekf1_gyro_bias", 3, "rad/s", "K_s", "EKF1's gyro bias"),
    Column("ekf1_attitude_variance", 3, "rad^2", "K_E", "EKF1's covariance diagonal: eta"),
    Column("ekf1_gyro_bias_variance", 3, "rad^2/s^2", "K_s", "EKF1's covariance diagonal: gyro bias"),
    Column("ekf1_innovation", 3, "rad", "K_E", "EKF1's innovation of this step's pose; NaN: no pose"),
    Column("ekf2_velocity", 3, "m/s", "K_h", "EKF2's v"),
    Column("ekf2_accel_bias", 3, "m/s^2", "K_s", "EKF2's accelerometer bias"),
    Column("ekf2_position", 3, "m", "K_E", "EKF2's xi"),
    Column("ekf2_velocity_variance", 3, "m^2/s^2", "K_h", "EKF2's covariance diagonal: v"),
    Column("ekf2_accel_bias_variance", 3, "m^2/s^4", "K_s", "EKF2's covariance diagonal: accelerometer bias"),
    Column("ekf2_position_variance", 3, "m^2", "K_E", "EKF2's covariance diagonal: xi"),
    Column("ekf2_innovation", 3, "m", "K_E", "EKF2's innovation of this step's pose; NaN: no pose"),
    *(Column(f"estimate_{name}", 3, _ESTIMATE_UNITS[name], _ESTIMATE_FRAMES[name], f"the estimate's {name}")
      for name in ESTIMATE_FIELDS),
    Column("imu_gyro", 3, "rad/s", "K_s", "the IMU sample used this step: gyro"),
    Column("imu_accel", 3, "m/s^2", "K_s", "the IMU sample used this step: specific force"),
    Column("pose_position", 3, "m", "K_E", "the pose fed this step: position"),
    Column("pose_attitude", 3, "rad", "K_E", "the pose fed this step: roll, pitch, yaw"),
    *(Column(f"control_{name}", OUT.shapes[name], *_OUT_UNITS[name], f"the cascades' {name}") for name in OUT),
    Column("rotor_speed_ref", 4, "rad/s", "motors 1..4", "Omega_d"),
    Column("reference", 4, "m, rad (yaw)", "K_E", "the prefilter's output: x, y, z, yaw"),
    Column("reference_rate", 4, "m/s, rad/s (yaw)", "K_E", "its rate"),
    Column("reference_acceleration", 4, "m/s^2, rad/s^2 (yaw)", "K_E", "its acceleration"),
    Column("target", 4, "m, rad (yaw)", "K_E", "the navigator's target: x, y, z, yaw"),
)
#: Handed over with each step.
ARRAYS = (
    Column("tachometer", 4, "rad/s", "motors 1..4", "measured rotor speeds"),
    Column("volts", 4, "V", "motors 1..4", "motor voltages applied"),
)
#: Computed by the log's writer from a block of rows (`derive`).
DERIVED = (
    Column("sec", 1, "s", "", "time_ns's whole seconds", integer=True),
    Column("nsec", 1, "ns", "", "time_ns's nanoseconds past them", integer=True),
    Column("truth_attitude", 3, "rad", "K_E", "SIMULATION TRUTH: roll, pitch, yaw (2.1) of the quaternion"),
    Column("body_quaternion", 4, "1", "K_h in K_E, (w, x, y, z)", "the estimate's attitude as a quaternion"),
    Column("held_target", 4, "m, rad (yaw)", "K_E", "target; with no navigator, the held reference"),
    Column("lift", 1, "N", "K_h", "control_lift; 0 when the cascades did not run"),
    Column("torque", 3, "N m", "K_h", "control_torque; 0 when the cascades did not run"),
    Column("attitude_ref", 3, "rad", "K_E", "control_attitude_ref; 0 when the cascades did not run"),
    Column("speed_ref", 4, "rad/s", "motors 1..4", "rotor_speed_ref; 0 when the cascades did not run"),
)


def derive(column) -> dict[str, np.ndarray]:
    """DERIVED of a block of rows, given column(name) -> the rows' (n, size) float64 values."""
    time_ns = column("time_ns")[:, 0].astype(np.int64)
    running = column("state") >= 2  # (n, 1): the cascades and the navigator ran this step
    held = np.where(running, column("target"), column("reference"))  # with no navigator the reference is held
    return {"sec": time_ns // NS, "nsec": time_ns % NS,
            "truth_attitude": eulers_from_quats(np.ascontiguousarray(column("truth_quaternion"))),
            "body_quaternion": quats_from_eulers(np.ascontiguousarray(column("estimate_attitude"))),
            "held_target": held, "lift": np.where(running, column("control_lift"), 0.0),
            "torque": np.where(running, column("control_torque"), 0.0),
            "attitude_ref": np.where(running, column("control_attitude_ref"), 0.0),
            "speed_ref": np.where(running, column("rotor_speed_ref"), 0.0)}


_STAMP = {"sec": Number("sec"), "nsec": Number("nsec")}


def _pose(position: str, quaternion: str) -> dict:
    """A Foxglove pose of a position and a (w, x, y, z) quaternion column, fields x, y, z(, w)."""
    return {"position": {k: Number(position, i) for i, k in enumerate("xyz")},
            "orientation": {k: Number(quaternion, i) for k, i in zip("xyzw", (1, 2, 3, 0))}}


def _transform(child: str, position: str, quaternion: str) -> dict:
    pose = _pose(position, quaternion)
    return {"timestamp": _STAMP, "parent_frame_id": topics.WORLD_FRAME, "child_frame_id": Text(orjson.dumps(child)),
            "translation": pose["position"], "rotation": pose["orientation"]}


_PHASE_JSON = (b"null", b"null", *(orjson.dumps(p.value) for p in PHASES))  # by row state
_BOOLEAN_JSON = (b"false", b"true")

TOPICS = (
    Topic(topics.TRUTH, topics.TRUTH_SCHEMA, ({
        "simulation_truth": True, "position": Array("truth_position"), "velocity": Array("truth_velocity"),
        "quaternion": Array("truth_quaternion"), "attitude": Array("truth_attitude"), "omega": Array("truth_omega"),
        "rotor_speeds": Array("truth_rotor_speeds")},)),
    Topic(topics.IMU, topics.IMU_SCHEMA, ({"gyro": Array("imu_gyro"), "accel": Array("imu_accel")},)),
    Topic(topics.TACHOMETER, topics.TACHOMETER_SCHEMA, ({"rotor_speeds": Array("tachometer")},)),
    Topic(topics.EKF1, topics.EKF1_SCHEMA, ({
        "state": Array(("ekf1_attitude", "ekf1_gyro_bias")),
        "covariance_diagonal": Array(("ekf1_attitude_variance", "ekf1_gyro_bias_variance")),
        "innovation": Nullable("ekf1_innovation")},)),
    Topic(topics.EKF2, topics.EKF2_SCHEMA, ({
        "state": Array(("ekf2_velocity", "ekf2_accel_bias", "ekf2_position")),
        "covariance_diagonal": Array(("ekf2_velocity_variance", "ekf2_accel_bias_variance", "ekf2_position_variance")),
        "innovation": Nullable("ekf2_innovation")},)),
    Topic(topics.ESTIMATE, topics.ESTIMATE_SCHEMA, ({name: Array(f"estimate_{name}") for name in ESTIMATE_FIELDS},)),
    Topic(topics.REFERENCE, topics.REFERENCE_SCHEMA, ({
        "target": Array("held_target"), "active_tag": Number("active_tag"), "phase": Choice("state", _PHASE_JSON),
        "filtered": [Array("reference"), Array("reference_rate"), Array("reference_acceleration")]},)),
    Topic(topics.CONTROL, topics.CONTROL_SCHEMA, ({
        "lift": Number("lift"), "torque": Array("torque"), "attitude_ref": Array("attitude_ref"),
        "rotor_speed_ref": Array("speed_ref"), "volts": Array("volts")},)),
    Topic(topics.POSE, topics.POSE_IN_FRAME_SCHEMA, ({
        "timestamp": _STAMP, "frame_id": topics.WORLD_FRAME, "pose": _pose("estimate_position", "body_quaternion")},)),
    Topic(topics.TRUTH_POSE, topics.POSE_IN_FRAME_SCHEMA, ({
        "timestamp": _STAMP, "frame_id": topics.WORLD_FRAME, "pose": _pose("truth_position", "truth_quaternion")},)),
    Topic(topics.TF, topics.FRAME_TRANSFORM_SCHEMA, (  # the estimate's transform, then the truth's, each step
        _transform(topics.BODY_FRAME, "estimate_position", "body_quaternion"),
        _transform(topics.TRUTH_FRAME, "truth_position", "truth_quaternion"))),
    Topic(topics.POSITIONING, topics.POSITIONING_SCHEMA, ({
        "position": Array("pose_position"), "attitude": Array("pose_attitude"),
        "external": Choice("pose_external", _BOOLEAN_JSON)},), when="pose_time_ns"),
    Topic(topics.POWER, topics.POWER_SCHEMA, ({
        "voltage": Number("battery_voltage"), "current": Number("battery_current")},), when="power_time_ns"),
)

STEP_RECORD = StepSchema(HANDED, GATHERED, ARRAYS, TOPICS, time="time_ns", derived=DERIVED, derive=derive)


_ESTIMATOR_SPAN = STEP_RECORD.row.span("ekf1_attitude", "estimate_accel_bias")  # the estimator's state and out


def gathered_views(vehicle) -> list[np.ndarray]:
    """The 1-D views of a LockstepVehicle's arrays that fill GATHERED, in order. The world and the flight
    stack allocate them once and update them in place (their kernels write into them). The estimator's exist
    from its first positioning sample on; before it, NaN stands in for them."""
    stack, est = vehicle.stack, vehicle.stack.estimator
    s = est.state
    if s is None:
        estimator = [np.full(_ESTIMATOR_SPAN.stop - _ESTIMATOR_SPAN.start, np.nan)]
    else:
        estimator = [s.x1, np.diagonal(s.p1), s.innovation1, s.x2, np.diagonal(s.p2), s.innovation2,
                     *(est.out[Estimate._fields.index(name)] for name in ESTIMATE_FIELDS)]
    return [vehicle.world.state, *estimator, est.inputs[INPUTS.span("gyro", "accel")],
            est.inputs[INPUTS.span("pose_position", "pose_attitude")], stack.out, stack.memory.speed_ref,
            stack.prefilter.state.reshape(-1), stack.target]


def row_state(navigator, armed: bool) -> tuple[int, int, int]:
    """(state, active_tag, active_waypoint) of a row: see HANDED."""
    if navigator is None:
        return int(armed), -1, -1
    items, index = navigator.items, navigator.index
    return 2 + PHASES.index(navigator.phase), items[index].tag if index < len(items) else -1, navigator.active_waypoint()

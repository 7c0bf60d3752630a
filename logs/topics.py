"""The flight log's contract: every topic an on-board MCAP log holds, with its JSON schema.

Every message is JSON (message encoding "json", schema encoding "jsonschema"). log_time is the vehicle's
simulated time in integer nanoseconds since the start of the run (publish_time the same). Frames and units
are quadstack's: K_E is ENU with the origin on the floor at the room's centre (m), bodies FLU, angles in
rad, quaternions (w, x, y, z), except the Foxglove topics, which follow Foxglove's schemas
(quaternion fields x, y, z, w; timestamps {sec, nsec}).

Per control step (100 Hz, one message per step, nothing decimated): TRUTH, IMU, TACHOMETER, EKF1, EKF2,
ESTIMATE, REFERENCE, CONTROL, and the Foxglove POSE, TRUTH_POSE and TF. Per positioning sample (50 Hz):
POSITIONING. Per power-module sample (10 Hz): POWER. On change only: STATUS, LOG (STATUSTEXT and the
commander's notices as foxglove.Log), MISSION, PARAMS (all at the start, then each change).
"""

import json

VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
VEC4 = {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4}


def _vec(n: int) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}


def _object(title: str, description: str, properties: dict) -> dict:
    return {"$schema": "http://json-schema.org/draft-07/schema#", "title": title, "description": description,
            "type": "object", "properties": properties, "required": list(properties)}


# ----- per control step -----
TRUTH = "/truth/state"
TRUTH_SCHEMA = _object(
    "quadstack.TruthState", "SIMULATION TRUTH: the world's state, not known on board.",
    {"simulation_truth": {"const": True},
     "position": VEC3,  # m, K_E
     "velocity": VEC3,  # m/s, K_E
     "quaternion": VEC4,  # (w, x, y, z), FLU body in K_E
     "attitude": VEC3,  # (roll, pitch, yaw) rad, (2.1)
     "omega": VEC3,  # rad/s, K_h
     "rotor_speeds": VEC4})  # rad/s, motors 1..4

IMU = "/sensors/imu"
IMU_SCHEMA = _object("quadstack.Imu", "The IMU sample the flight stack used this step, in K_s.",
                     {"gyro": VEC3, "accel": VEC3})  # rad/s; m/s^2 specific force

TACHOMETER = "/sensors/tachometer"
TACHOMETER_SCHEMA = _object("quadstack.Tachometer", "Measured rotor speeds (rad/s), motors 1..4.",
                            {"rotor_speeds": VEC4})

EKF1 = "/estimator/ekf1"
EKF1_SCHEMA = _object(
    "quadstack.Ekf1", "EKF1 after this step: state (eta rad, gyro bias rad/s in K_s), covariance diagonal, and "
    "the innovation of its last pose update (rad; null when no pose arrived this step).",
    {"state": _vec(6), "covariance_diagonal": _vec(6),
     "innovation": {"oneOf": [VEC3, {"type": "null"}]}})

EKF2 = "/estimator/ekf2"
EKF2_SCHEMA = _object(
    "quadstack.Ekf2", "EKF2 after this step: state (v m/s in K_h, accel bias m/s^2 in K_s, xi m in K_E), "
    "covariance diagonal, and the innovation of its last position update (m; null when none this step).",
    {"state": _vec(9), "covariance_diagonal": _vec(9),
     "innovation": {"oneOf": [VEC3, {"type": "null"}]}})

ESTIMATE = "/estimator/estimate"
ESTIMATE_SCHEMA = _object(
    "quadstack.Estimate", "What the controller used: the estimate in K_E / K_h.",
    {"position": VEC3, "velocity": VEC3, "attitude": VEC3, "omega": VEC3,
     "gyro_bias": VEC3, "accel_bias": VEC3})

REFERENCE = "/control/reference"
REFERENCE_SCHEMA = _object(
    "quadstack.Reference", "The navigator's target (x, y, z m, yaw rad), the active waypoint's tag (-1: "
    "none) and the prefilter's output: value, rate and acceleration of x, y, z, yaw (rows).",
    {"target": VEC4, "active_tag": {"type": "integer"}, "phase": {"type": ["string", "null"]},
     "filtered": {"type": "array", "items": VEC4, "minItems": 3, "maxItems": 3}})

CONTROL = "/control/output"
CONTROL_SCHEMA = _object(
    "quadstack.Control", "The cascades' output this step: lift f (N), torque tau (N m, K_h), attitude "
    "reference (rad), rotor speed reference Omega_d (rad/s) and motor voltages (V).",
    {"lift": {"type": "number"}, "torque": VEC3, "attitude_ref": VEC3, "rotor_speed_ref": VEC4,
     "volts": VEC4})

# ----- Foxglove well-known schemas (https://docs.foxglove.dev/docs/visualization/message-schemas) -----
TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                         "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
        "required": ["sec", "nsec"]}
VECTOR3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}, "required": list("xyz")}
QUATERNION = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}, "required": list("xyzw")}
POSE_FIELDS = {"type": "object", "properties": {"position": VECTOR3, "orientation": QUATERNION},
               "required": ["position", "orientation"]}
POSE_IN_FRAME_SCHEMA = _object("foxglove.PoseInFrame", "A timestamped pose for an entity in a frame",
                               {"timestamp": TIME, "frame_id": {"type": "string"}, "pose": POSE_FIELDS})
FRAME_TRANSFORM_SCHEMA = _object(
    "foxglove.FrameTransform", "A transform between two reference frames in 3D space",
    {"timestamp": TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
     "translation": VECTOR3, "rotation": QUATERNION})
LOG_SCHEMA = _object(
    "foxglove.Log", "A log message",
    {"timestamp": TIME, "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
     "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
     "line": {"type": "integer", "minimum": 0}})
WORLD_FRAME, BODY_FRAME, TRUTH_FRAME = "world", "vehicle", "vehicle_truth"

POSE = "/foxglove/pose"  # foxglove.PoseInFrame: the estimate, frame "world"
TRUTH_POSE = "/foxglove/truth_pose"  # foxglove.PoseInFrame: SIMULATION TRUTH, frame "world"
TF = "/tf"  # foxglove.FrameTransform world -> vehicle (estimate), and world -> vehicle_truth

# ----- per sensor sample -----
POSITIONING = "/sensors/positioning"
POSITIONING_SCHEMA = _object(
    "quadstack.Positioning", "A pose measurement the flight stack received (built-in positioning system or "
    "an external pose over MAVLink): position (m, K_E) and attitude (rad).",
    {"position": VEC3, "attitude": VEC3, "external": {"type": "boolean"}})

POWER = "/sensors/power"
POWER_SCHEMA = _object("quadstack.Power", "The power module: battery voltage (V) and current (A).",
                       {"voltage": {"type": "number"}, "current": {"type": "number"}})

# ----- on change -----
STATUS = "/vehicle/status"
STATUS_SCHEMA = _object(
    "quadstack.Status", "Commander state, written at the start and at every change: mode, armed, landed "
    "state, active failsafe (null: none) and the event that changed it.",
    {"mode": {"type": "string"}, "armed": {"type": "boolean"}, "landed_state": {"type": "string"},
     "failsafe": {"type": ["string", "null"]}, "event": {"type": "string"}})

LOG = "/vehicle/log"  # foxglove.Log: STATUSTEXT lines and commander notices (level 1 debug .. 5 fatal)

MISSION = "/vehicle/mission"
MISSION_SCHEMA = _object(
    "quadstack.Mission", "The mission the vehicle holds, at the start and whenever it changes (K_E, m, rad).",
    {"items": {"type": "array", "items": {
        "type": "object", "properties": {"kind": {"type": "string"}, "position": VEC3,
                                         "yaw": {"type": ["number", "null"]}, "tag": {"type": "integer"}},
        "required": ["kind", "position", "tag"]}}})

PARAMS = "/vehicle/params"
PARAMS_SCHEMA = _object(
    "quadstack.Params", "Parameter values: all of them at the start (initial = true), then each change.",
    {"values": {"type": "object", "additionalProperties": {"type": "number"}}, "initial": {"type": "boolean"}})

#: topic -> schema; the schema's title is its MCAP schema name.
SCHEMAS = {
    TRUTH: TRUTH_SCHEMA, IMU: IMU_SCHEMA, TACHOMETER: TACHOMETER_SCHEMA, EKF1: EKF1_SCHEMA, EKF2: EKF2_SCHEMA,
    ESTIMATE: ESTIMATE_SCHEMA, REFERENCE: REFERENCE_SCHEMA, CONTROL: CONTROL_SCHEMA,
    POSE: POSE_IN_FRAME_SCHEMA, TRUTH_POSE: POSE_IN_FRAME_SCHEMA, TF: FRAME_TRANSFORM_SCHEMA,
    POSITIONING: POSITIONING_SCHEMA, POWER: POWER_SCHEMA, STATUS: STATUS_SCHEMA, LOG: LOG_SCHEMA,
    MISSION: MISSION_SCHEMA, PARAMS: PARAMS_SCHEMA,
}
PER_STEP = (TRUTH, IMU, TACHOMETER, EKF1, EKF2, ESTIMATE, REFERENCE, CONTROL, POSE, TRUTH_POSE)
#: TF carries two transforms per step (estimate and truth), so it has 2 messages per step.

#: File metadata record "quadstack" (MCAP Metadata): seed, software version, vehicle id, parameter file.
METADATA_NAME = "quadstack"
METADATA_KEYS = ("seed", "software_version", "vehicle_id", "parameter_file", "started_utc")


def schema_bytes(topic: str) -> bytes:
    return json.dumps(SCHEMAS[topic], separators=(",", ":")).encode()


def schema_name(topic: str) -> str:
    return SCHEMAS[topic]["title"]

"""Per-step record of a lockstep flight: truth, measurements, estimates, references and control signals.

Arrays are indexed by control step (100 Hz). Positioning measurements are stored at their own rate with
their own times. This is an in-memory record for metrics and plots; the MCAP flight log
(logs/flight_log.py) is the record on disk.
"""

from dataclasses import dataclass, field

import numpy as np

from frames.rotations import euler_from_quat
from quadstack.lockstep import LockstepVehicle


@dataclass
class FlightRecord:
    time: list = field(default_factory=list)  # s
    true_pos: list = field(default_factory=list)
    true_vel: list = field(default_factory=list)
    true_att: list = field(default_factory=list)  # wrapped yaw
    est_pos: list = field(default_factory=list)
    est_vel: list = field(default_factory=list)
    est_att: list = field(default_factory=list)  # continuous yaw
    est_pos_std: list = field(default_factory=list)
    est_att_std: list = field(default_factory=list)
    est_gyro_bias: list = field(default_factory=list)
    est_accel_bias: list = field(default_factory=list)
    ref_pos: list = field(default_factory=list)  # prefilter output
    target_pos: list = field(default_factory=list)  # step reference (active waypoint)
    ref_yaw: list = field(default_factory=list)
    lift: list = field(default_factory=list)
    torque: list = field(default_factory=list)
    volts: list = field(default_factory=list)
    rotor_speed: list = field(default_factory=list)
    armed: list = field(default_factory=list)
    active_waypoint: list = field(default_factory=list)
    meas_time: list = field(default_factory=list)
    meas_pos: list = field(default_factory=list)
    meas_att: list = field(default_factory=list)
    meas_true_pos: list = field(default_factory=list)
    meas_true_att: list = field(default_factory=list)
    true_gyro_bias: np.ndarray | None = None
    true_accel_bias: np.ndarray | None = None

    def sample(self, v: LockstepVehicle) -> None:
        """Record the state after the vehicle's last step."""
        s, stack, est = v.world.state, v.stack, v.stack.estimate
        self.time.append(v.time_ns * 1e-9)
        self.true_pos.append(s[0:3].copy())
        self.true_vel.append(s[3:6].copy())
        self.true_att.append(euler_from_quat(s[6:10]))
        nan3 = np.full(3, np.nan)
        if est is None:
            for name in ("est_pos", "est_vel", "est_att", "est_pos_std", "est_att_std", "est_gyro_bias", "est_accel_bias"):
                getattr(self, name).append(nan3)
        else:
            st = stack.estimator.state
            self.est_pos.append(est.position)
            self.est_vel.append(est.velocity)
            self.est_att.append(est.attitude)
            self.est_pos_std.append(np.sqrt(np.diag(st.p2)[6:9]))
            self.est_att_std.append(np.sqrt(np.diag(st.p1)[0:3]))
            self.est_gyro_bias.append(est.gyro_bias)
            self.est_accel_bias.append(est.accel_bias)
        out, nav = stack.output, stack.navigator
        ref = out.reference
        self.ref_pos.append(ref[0, :3] if ref is not None else nan3)
        self.ref_yaw.append(ref[0, 3] if ref is not None else np.nan)
        self.target_pos.append(nav.target.copy() if nav else nan3)
        self.lift.append(out.lift)
        self.torque.append(out.torque if out.torque is not None else np.zeros(3))
        self.volts.append(out.volts.copy())
        self.rotor_speed.append(s[13:17].copy())
        self.armed.append(stack.armed)
        self.active_waypoint.append(nav.active_waypoint() if nav else -1)
        for p in v.batch.pose:
            self.meas_time.append(p.time_ns * 1e-9)
            self.meas_pos.append(p.position)
            self.meas_att.append(p.attitude)
            self.meas_true_pos.append(s[0:3].copy())
            self.meas_true_att.append(euler_from_quat(s[6:10]))

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for name, value in self.__dict__.items():
            out[name] = np.asarray(value) if isinstance(value, list) else value
        return out


def attitude_error(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """estimate - truth with the yaw difference wrapped into [-pi, pi)."""
    e = estimate - truth
    e[..., 2] = (e[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return e


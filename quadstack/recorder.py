"""The in-memory record of a lockstep flight, for metrics and plots: every control step's row of the step
record (quadstack/step_record.py), from the first step on, in this process's memory (logs.row_ring.RowStore).

`arrays` gives the figures' per-step arrays (logs/figures.py's keys, which logs.tools.record_from_log also
builds from a flight log). Positioning measurements are the poses fed to the flight stack, at their own
times, with the truth of the step that ended at each pose's time. The MCAP flight log
(quadstack/flight_log.py) is the record on disk.
"""

import numpy as np

from frames.rotations import eulers_from_quats
from logs.row_ring import RowStore
from quadstack.step_record import STEP_RECORD, gathered_views, row_state

_NO_POWER = (-1, 0.0, 0.0)  # (time_ns, voltage, current) when no power-module sample came this step


class FlightRecord:
    """Rows of STEP_RECORD, one per `sample`; the true IMU biases when the caller knows them."""

    def __init__(self):
        self.store = RowStore(STEP_RECORD)
        self._estimating: bool | None = None  # whether the bound views include the estimator's (None: unbound)
        self.true_gyro_bias: np.ndarray | None = None
        self.true_accel_bias: np.ndarray | None = None

    def column(self, name: str) -> np.ndarray:
        """A column of the step record over the steps sampled, (n, *shape)."""
        return self.store.column(name)

    def sample(self, v) -> None:
        """Record the LockstepVehicle's last step."""
        stack, store = v.stack, self.store
        estimating = stack.estimator.state is not None
        if estimating is not self._estimating:
            store.bind(gathered_views(v))
            self._estimating = estimating
        state, tag, waypoint = row_state(stack.navigator, stack.armed)
        pose, power = v.pose, v.power or _NO_POWER
        while store.publish(store.table_address, stack.last_rotor_speeds, v.volts, v.world.time_ns, state, tag,
                            waypoint, -1 if pose is None else pose.time_ns, v.pose_external, power[0], power[1],
                            power[2]) < 0:
            store.grow()

    def arrays(self) -> dict[str, np.ndarray]:
        """The figures' arrays: per step, and the measurements at their own times (see the module's doc)."""
        c = self.column
        time_ns = c("time_ns")[:, 0].astype(np.int64)
        state = c("state")[:, 0]
        running = (state >= 2)[:, None]  # the navigator and the cascades ran
        reference, nan = c("reference"), np.nan
        true_att = eulers_from_quats(np.ascontiguousarray(c("truth_quaternion")))
        fed = c("pose_time_ns")[:, 0] >= 0
        pose_ns = c("pose_time_ns")[fed, 0].astype(np.int64)
        at = np.searchsorted(time_ns, pose_ns)  # the step that ended at each pose's time
        if not np.array_equal(time_ns[np.minimum(at, len(time_ns) - 1)], pose_ns):
            raise ValueError("a pose's time is not the end of a recorded step")
        return {
            "time": time_ns * 1e-9, "true_pos": c("truth_position"), "true_vel": c("truth_velocity"),
            "true_att": true_att,  # yaw wrapped
            "est_pos": c("estimate_position"), "est_vel": c("estimate_velocity"),
            "est_att": c("estimate_attitude"),  # yaw continuous
            "est_pos_std": np.sqrt(c("ekf2_position_variance")), "est_att_std": np.sqrt(c("ekf1_attitude_variance")),
            "est_gyro_bias": c("estimate_gyro_bias"), "est_accel_bias": c("estimate_accel_bias"),
            "ref_pos": np.where(running, reference[:, :3], nan),  # prefilter output
            "target_pos": np.where(running, c("target")[:, :3], nan),  # step reference (active waypoint)
            "ref_yaw": np.where(running[:, 0], reference[:, 3], nan),
            "lift": np.where(running[:, 0], c("control_lift")[:, 0], 0.0),
            "torque": np.where(running, c("control_torque"), 0.0),
            "clips": np.where(running[:, 0], c("control_clips")[:, 0], 0.0),  # mu outputs clipped
            "volts": c("volts"), "rotor_speed": c("truth_rotor_speeds"), "armed": state >= 1,
            "active_waypoint": c("active_waypoint")[:, 0].astype(int),
            "meas_time": pose_ns * 1e-9, "meas_pos": c("pose_position")[fed], "meas_att": c("pose_attitude")[fed],
            "meas_true_pos": c("truth_position")[at], "meas_true_att": true_att[at],
            "true_gyro_bias": self.true_gyro_bias, "true_accel_bias": self.true_accel_bias,
        }


def attitude_error(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """estimate - truth with the yaw difference wrapped into [-pi, pi)."""
    e = estimate - truth
    e[..., 2] = (e[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return e

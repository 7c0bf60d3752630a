"""The on-board flight stack of one vehicle: estimator, navigator, prefilter and controller (backstepping or mu).

The SITL runner (or, later, real hardware) calls `step` every CONTROL_PERIOD with the sensor samples of
that period and applies the returned motor voltages until the next call. The controller sees only the
estimates, never the true state.

A `FlightStack` is the handle on one row of a `flightstack.fleet.FleetStack` (a fleet of one when constructed
alone): its attributes are views into that row, its methods the per-vehicle events (arming, missions,
parameters), and `step` runs the fleet's compiled step on its row alone.
"""

from dataclasses import dataclass

import numpy as np

from flightstack import fleet as fleet_rows
from flightstack.config import CONTROL_PERIOD, control_config, estimator_config, estimator_initial_std, imu_mounting
from flightstack.control import backstepping
from flightstack.control.backstepping import ControlMemory
from flightstack.control.mu_onboard import MuController, arming_refusal
from flightstack.control.step import CONFIG, OUT, OUT_ATT_REF, OUT_CLIPS, OUT_LIFT, OUT_TORQUE, OUT_VOLTS, VOLTS_MAX
from flightstack.estimation.estimator import Estimate, StateEstimator
from flightstack.fleet import FLEET_INPUTS, SETTING_PARAMS, SETTINGS, STATUS, FleetStack
from flightstack.guidance.prefilter import Prefilter
from flightstack.mission import MissionItem
from flightstack.navigator import Navigator, Phase, pack_items
from flightstack.params import ParamRegistry

#: The control layouts live with their kernels (flightstack.control.step); the stack's users find them here too.
__all__ = ["CONFIG", "OUT", "OUT_ATT_REF", "OUT_CLIPS", "OUT_LIFT", "OUT_TORQUE", "OUT_VOLTS", "ControlOutput", "FlightStack"]


@dataclass
class ControlOutput:
    """What the controller decided this step (for logs and plots)."""

    volts: np.ndarray  # V, motors 1..4
    lift: float = 0.0  # f, N
    torque: np.ndarray | None = None  # T, N m
    attitude_ref: np.ndarray | None = None  # (phi_d, theta_d, psi_d), rad
    rotor_speed_ref: np.ndarray | None = None  # Omega_d, rad/s
    reference: np.ndarray | None = None  # prefilter state (3, 4): value, rate, accel of x, y, z, yaw


_ARMED, _NAVIGATING, _STEPPED = STATUS.start("armed"), STATUS.start("navigating"), STATUS.start("stepped")
_BATTERY_VOLTAGE, _BATTERY_CURRENT = STATUS.start("battery_voltage"), STATUS.start("battery_current")
_IN_HAS_POSE, _IN_HAS_POWER = FLEET_INPUTS.start("has_pose"), FLEET_INPUTS.start("has_power")
_IN_POWER_VOLTAGE, _IN_POWER_CURRENT = FLEET_INPUTS.start("power_voltage"), FLEET_INPUTS.start("power_current")


class FlightStack:
    def __init__(self, registry: ParamRegistry | None = None, fleet: FleetStack | None = None):
        """registry: this vehicle's parameters (default: a fresh registry); fleet: the fleet to join (its next
        row; default: a fleet of one)."""
        self.params = registry or ParamRegistry()
        self.dt = CONTROL_PERIOD
        self.fleet = fleet or FleetStack(1)
        self.row = self.fleet.attach(self)
        self._indices = np.array([self.row], dtype=np.int64)
        self._inputs = self.fleet.inputs[self.row]
        v = self.fleet.row_views(self.row)
        self._status, self._settings, self._nav_row = v["status"], v["settings"], v["nav"]
        self._mu_arrays = (v["mu_config"], v["mu_state"], v["mu_started"])
        self.estimator = StateEstimator(estimator_config(self.params), *imu_mounting(self.params),
                                        estimator_initial_std(self.params), {
                                            "buffer": v["est_buffer"], "books": v["est_books"],
                                            "inputs": v["est_inputs"], "out": v["est_out"],
                                            "packed": v["est_config"], "work": v["est_work"]})
        self.prefilter = Prefilter(self.params["REF_TF_POS"], self.params["REF_TF_YAW"], self.dt, v["prefilter"])
        self.memory = ControlMemory(v["memory"])
        self.mu: MuController | None = None  # the mu controllers when CTRL_TYPE = 1
        self._navigator: Navigator | None = None
        self.out = v["out"]  # the cascades' last output (OUT layout): V, N, N m (K_h), rad
        self.target = v["target"]  # the navigator's last target: x, y, z (m, K_E), yaw (rad)
        self._packed_control = v["control"]  # CONFIG
        self.params.listeners.append(self._params_changed)
        self.repack()

    def _params_changed(self, name: str) -> None:
        self.fleet.mark_dirty(self.row)

    def repack(self) -> None:
        """Refresh the row's configs from the parameters (after a change: the fleet calls it before its step)."""
        self.fleet.dirty.discard(self.row)
        self.control = control_config(self.params)
        self.estimator.configure(estimator_config(self.params), *imu_mounting(self.params))
        self.prefilter.set_time_constants(self.params["REF_TF_POS"], self.params["REF_TF_YAW"])
        self._packed_control[:] = CONFIG.pack(control=backstepping.pack(self.control), prefilter_a=self.prefilter.a,
                                              prefilter_b=self.prefilter.b)
        self._settings[:] = SETTINGS.pack(**{k: self.params[name] for k, name in SETTING_PARAMS.items()})
        self._apply_voltage_limit()
        if self.params["CTRL_TYPE"] == 1:
            self.mu = MuController(self.params["MU_XY_FRAME"] == 1, self.params["MU_TILT_COMP"] == 1,
                                   self.params["MU_REF_BALANCE"] == 1, self._mu_arrays)
        else:
            self.mu = None

    def _refresh(self) -> None:
        if self.row in self.fleet.dirty:
            self.repack()

    @property
    def armed(self) -> bool:
        return bool(self._status[_ARMED] == 1.0)

    @property
    def navigator(self) -> Navigator | None:
        """The mission being flown; None when disarmed or idling (the fleet's step drops it on landing)."""
        return self._navigator if self._status[_NAVIGATING] == 1.0 else None

    @property
    def last_gyro(self) -> np.ndarray | None:
        """Last IMU sample (rad/s, K_s); None before the first step."""
        return self._inputs[fleet_rows.IN_GYRO].copy() if self._status[_STEPPED] == 1.0 else None

    @property
    def last_accel(self) -> np.ndarray | None:
        """Last specific force sample (m/s^2, K_s); None before the first step."""
        return self._inputs[fleet_rows.IN_ACCEL].copy() if self._status[_STEPPED] == 1.0 else None

    @property
    def last_rotor_speeds(self) -> np.ndarray:
        """rad/s, the last tachometer sample (a view)."""
        return self._inputs[fleet_rows.IN_ROTOR_SPEEDS]

    @property
    def battery_voltage(self) -> float | None:
        """V, the last power-module reading; None before the first."""
        v = self._status[_BATTERY_VOLTAGE]
        return None if v != v else float(v)

    @property
    def battery_current(self) -> float | None:
        """A."""
        a = self._status[_BATTERY_CURRENT]
        return None if a != a else float(a)

    def power_sample(self, voltage: float, current: float) -> None:
        """A power-module reading: the battery voltage is the motors' limit (never above MOT_V_MAX)."""
        u = self._inputs
        u[_IN_POWER_VOLTAGE], u[_IN_POWER_CURRENT], u[_IN_HAS_POWER] = voltage, current, 1.0
        self._status[_BATTERY_VOLTAGE], self._status[_BATTERY_CURRENT] = voltage, current
        self._apply_voltage_limit()

    def _apply_voltage_limit(self) -> None:
        limit = self.params["MOT_V_MAX"]
        if self.battery_voltage is not None:
            limit = min(limit, self.battery_voltage)
        self._packed_control[VOLTS_MAX] = limit

    @property
    def estimate(self) -> Estimate | None:
        return self.estimator.estimate

    @property
    def output(self) -> ControlOutput:
        """What the controller decided in the last step (copies)."""
        o = self.out
        if not self.armed:
            return ControlOutput(volts=np.zeros(4))
        if self.navigator is None:
            return ControlOutput(volts=np.full(4, self.params["MOT_V_IDLE"]))
        return ControlOutput(o[OUT_VOLTS].copy(), float(o[OUT_LIFT]), o[OUT_TORQUE].copy(), o[OUT_ATT_REF].copy(),
                             self.memory.speed_ref.copy(), self.prefilter.state.copy())

    @property
    def max_lift(self) -> float:
        """4 b Omega_max^2 (N): the lift of all four rotors at the motors' voltage limit."""
        return 4.0 * self.control.lift_b * backstepping.max_rotor_speed(self.control) ** 2

    @property
    def measured_lift(self) -> float:
        """b sum(Omega^2) (N) from the tachometers' last rotor speeds, (2.8)."""
        return self.control.lift_b * float(self.last_rotor_speeds @ self.last_rotor_speeds)

    @property
    def phase(self) -> Phase | None:
        return self.navigator.phase if self.navigator else None

    def arming_refusal(self) -> str | None:
        """Why the selected controller may not fly with the present parameters, or None."""
        self._refresh()
        return arming_refusal(self.control) if self.mu is not None else None

    def arm(self) -> None:
        """Motors to idle (MOT_V_IDLE) until a mission starts. Raises RuntimeError when arming_refusal says why not."""
        why = self.arming_refusal()
        if why:
            raise RuntimeError(why)
        self._status[_ARMED] = 1.0
        self.params.armed = True
        self._status[_NAVIGATING] = 0.0
        self._reset_control()

    def disarm(self) -> None:
        self._status[_ARMED] = 0.0
        self.params.armed = False
        self._status[_NAVIGATING] = 0.0
        self._reset_control()

    def _reset_control(self) -> None:
        self.memory.reset()
        if self.mu is not None:
            self.mu.reset()

    def start_mission(self, items: list[MissionItem], home: np.ndarray | None = None) -> None:
        """Arm (if needed) and fly `items` from where the vehicle is. Needs a running estimator.

        home: the take-off position (for TAKEOFF heights and landing detection); default: here, when
        starting from the ground, or the current mission's home when already flying. In the air the
        reference continues smoothly from where it is.
        """
        est = self.estimator.estimate
        if est is None:
            raise RuntimeError("no estimate yet: the positioning system has not been heard")
        flying = self.armed and self.navigator is not None
        if home is None:
            home = self.navigator.home if flying else est.position
        yaw = float(self.prefilter.state[0, 3]) if flying else float(est.attitude[2])
        start = self.prefilter.state[0, :3].copy() if flying else est.position
        if not self.armed:
            self.arm()
        if not flying:
            self.prefilter.reset(est.position, yaw)
            if self.mu is not None:
                self.mu.reset()
        first = self.fleet.place_items(self.row, pack_items(items))
        self._navigator = Navigator(items, home, yaw, start, self._nav_row, self.fleet.pool, first)
        self._status[_NAVIGATING] = 1.0

    def pool_moved(self, pool: np.ndarray) -> None:
        """The fleet's item pool was reallocated: the navigator walks its items there."""
        if self._navigator is not None:
            self._navigator.pool = pool

    def step(self, gyro, accel, rotor_speeds, pose_position=None, pose_attitude=None,
             pose_variance=None) -> np.ndarray:
        """One control period: sensor samples in (K_s for the IMU), motor voltages out (V). pose_variance: an
        external pose's (6,) variances (position m^2 per K_E axis, roll, pitch, yaw rad^2), used unless
        EKF_EV_NOISE_MD = 1."""
        u = self._inputs
        u[fleet_rows.IN_GYRO] = gyro
        u[fleet_rows.IN_ACCEL] = accel
        u[fleet_rows.IN_ROTOR_SPEEDS] = rotor_speeds
        if pose_position is None:
            u[_IN_HAS_POSE] = 0.0
        else:
            u[fleet_rows.IN_POSE_POSITION] = pose_position
            u[fleet_rows.IN_POSE_ATTITUDE] = pose_attitude
            u[fleet_rows.IN_POSE_VARIANCE] = np.nan if pose_variance is None else pose_variance
            u[_IN_HAS_POSE] = 1.0
        self.fleet.step(self._indices)
        u[_IN_HAS_POWER] = 0.0
        return self.fleet.volts[self.row].copy()

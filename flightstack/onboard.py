"""The on-board flight stack of one vehicle: estimator, navigator, prefilter and controller (backstepping or mu).

The SITL runner (or, later, real hardware) calls `step` every CONTROL_PERIOD with the sensor samples of
that period and applies the returned motor voltages until the next call. The controller sees only the
estimates, never the true state.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.config import CONTROL_PERIOD, control_config, estimator_config, estimator_initial_std, imu_mounting
from flightstack.control import backstepping
from flightstack.control.backstepping import ControlMemory
from flightstack.control.mu_onboard import MuController, arming_refusal
from flightstack.control.mu_onboard import control_step as mu_control_step
from flightstack.estimation.estimator import Estimate, StateEstimator
from flightstack.guidance.prefilter import Prefilter, prefilter_step
from flightstack.mission import MissionItem
from flightstack.navigator import Navigator, Phase
from flightstack.params import ParamRegistry
from packing.layout import Layout


@dataclass
class ControlOutput:
    """What the controller decided this step (for logs and plots)."""

    volts: np.ndarray  # V, motors 1..4
    lift: float = 0.0  # f, N
    torque: np.ndarray | None = None  # T, N m
    attitude_ref: np.ndarray | None = None  # (phi_d, theta_d, psi_d), rad
    rotor_speed_ref: np.ndarray | None = None  # Omega_d, rad/s
    reference: np.ndarray | None = None  # prefilter state (3, 4): value, rate, accel of x, y, z, yaw


#: FlightStack.out, as _reference_and_control (or _reference_and_mu_control) writes it: motor voltages (V), lift f
#: (N), torque (N m, K_h), attitude reference (rad; the mu controllers have none: 0, 0, Psi_d), the number of
#: outputs the mu controllers clipped this step (backstepping: 0).
OUT = Layout([("volts", 4), ("lift", 1), ("torque", 3), ("attitude_ref", 3), ("clips", 1)], size=12)
OUT_VOLTS, OUT_TORQUE, OUT_ATT_REF = OUT["volts"], OUT["torque"], OUT["attitude_ref"]
OUT_LIFT, OUT_CLIPS = OUT.start("lift"), OUT.start("clips")
#: _reference_and_control's config: the packed ControlConfig, then the prefilter's a (4x3x3) and b (3x4).
CONFIG = Layout([("control", backstepping.N_CONFIG), ("prefilter_a", (4, 3, 3)), ("prefilter_b", (3, 4))])
_CONTROL, _PREFILTER_A, _PREFILTER_B = (CONFIG[name] for name in CONFIG)
_MEMORY_SPEED_REF, _MEMORY_SPEED_REF_RATE = backstepping.MEMORY["speed_ref"], backstepping.MEMORY["speed_ref_rate"]
_PREFILTER_A_SHAPE, _PREFILTER_B_SHAPE = CONFIG.shapes["prefilter_a"], CONFIG.shapes["prefilter_b"]
#: The estimate rows (Estimate's order) the cascades read.
_EST_ATTITUDE, _EST_ATTITUDE_RATE, _EST_POSITION, _EST_VELOCITY = (Estimate._fields.index(name) for name in (
    "attitude", "attitude_rate", "position", "velocity"))


@njit(cache=True)
def _reference_and_control(est, rotor_speeds, pf_state, target, memory, config, out, dt):
    """Prefilter one step toward the target, then run the cascades on the estimate rows `est`.

    config: the CONFIG layout; memory: ControlMemory's buffer; out: the OUT layout.
    """
    prefilter_step(pf_state, config[_PREFILTER_A].reshape(_PREFILTER_A_SHAPE),
                   config[_PREFILTER_B].reshape(_PREFILTER_B_SHAPE), target)
    c = backstepping.unpack(config[_CONTROL])
    volts, lift, torque, att_ref = backstepping.control_step(
        est[_EST_POSITION], est[_EST_VELOCITY], est[_EST_ATTITUDE], est[_EST_ATTITUDE_RATE], rotor_speeds, pf_state,
        memory[_MEMORY_SPEED_REF], memory[_MEMORY_SPEED_REF_RATE], dt, c)
    out[OUT_VOLTS] = volts
    out[OUT_LIFT] = lift
    out[OUT_TORQUE] = torque
    out[OUT_ATT_REF] = att_ref


@njit(cache=True)
def _reference_and_mu_control(est, rotor_speeds, pf_state, target, memory, mu_state, mu_config, config, out, dt):
    """Prefilter one step toward the target, then the mu controllers (mu_onboard.control_step) in place of both
    cascades, the allocation (2.48) and the motor loop (2.46). mu_state, mu_config: mu_onboard's STATE, CONFIG."""
    prefilter_step(pf_state, config[_PREFILTER_A].reshape(_PREFILTER_A_SHAPE),
                   config[_PREFILTER_B].reshape(_PREFILTER_B_SHAPE), target)
    c = backstepping.unpack(config[_CONTROL])
    torque = out[OUT_TORQUE]
    torque[0], torque[1], torque[2], lift, clips = mu_control_step(est, pf_state, mu_state, mu_config, c)
    out[OUT_VOLTS] = backstepping.drive_motors(torque, lift, rotor_speeds, memory[_MEMORY_SPEED_REF],
                                               memory[_MEMORY_SPEED_REF_RATE], dt, c)
    out[OUT_LIFT] = lift
    att_ref = out[OUT_ATT_REF]
    att_ref[0], att_ref[1], att_ref[2] = 0.0, 0.0, pf_state[0, 3]
    out[OUT_CLIPS] = clips


class FlightStack:
    def __init__(self, registry: ParamRegistry | None = None):
        self.params = registry or ParamRegistry()
        self.dt = CONTROL_PERIOD
        self.estimator = StateEstimator(estimator_config(self.params), *imu_mounting(self.params),
                                        estimator_initial_std(self.params))
        self.prefilter = Prefilter(self.params["REF_TF_POS"], self.params["REF_TF_YAW"], self.dt)
        self.memory = ControlMemory()
        self.mu: MuController | None = None  # the mu controllers when CTRL_TYPE = 1
        self.navigator: Navigator | None = None
        self.armed = False
        self.out = np.zeros(OUT.size)  # the cascades' last output (OUT layout): V, N, N m (K_h), rad
        self.target = np.zeros(4)  # the navigator's last target: x, y, z (m, K_E), yaw (rad)
        self.last_gyro: np.ndarray | None = None  # last IMU sample, K_s
        self.last_accel: np.ndarray | None = None
        self.last_rotor_speeds = np.zeros(4)  # rad/s, last tachometer sample
        self.battery_voltage: float | None = None  # V, last power-module reading
        self.battery_current: float | None = None  # A
        self._config_version = -1
        self._rebuild()

    def _rebuild(self) -> None:
        """Refresh the compiled configs after a parameter change."""
        if self._config_version == self.params.version:
            return
        self.control = control_config(self.params)
        self.estimator.configure(estimator_config(self.params), *imu_mounting(self.params))
        self.prefilter.set_time_constants(self.params["REF_TF_POS"], self.params["REF_TF_YAW"])
        self._packed_control = CONFIG.pack(control=backstepping.pack(self.control), prefilter_a=self.prefilter.a,
                                           prefilter_b=self.prefilter.b)
        self._apply_voltage_limit()
        if self.params["CTRL_TYPE"] == 1:
            self.mu = MuController(self.params["MU_XY_FRAME"] == 1, self.params["MU_TILT_COMP"] == 1,
                                   self.params["MU_REF_BALANCE"] == 1)
        else:
            self.mu = None
        self._config_version = self.params.version

    def power_sample(self, voltage: float, current: float) -> None:
        """A power-module reading: the battery voltage is the motors' limit (never above MOT_V_MAX)."""
        self.battery_voltage, self.battery_current = voltage, current
        self._apply_voltage_limit()

    def _apply_voltage_limit(self) -> None:
        limit = self.params["MOT_V_MAX"]
        if self.battery_voltage is not None:
            limit = min(limit, self.battery_voltage)
        self._packed_control[_VOLTS_MAX] = limit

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
        self._rebuild()
        return arming_refusal(self.control) if self.mu is not None else None

    def arm(self) -> None:
        """Motors to idle (MOT_V_IDLE) until a mission starts. Raises RuntimeError when arming_refusal says why not."""
        why = self.arming_refusal()
        if why:
            raise RuntimeError(why)
        self.armed = True
        self.params.armed = True
        self.navigator = None
        self._reset_control()

    def disarm(self) -> None:
        self.armed = False
        self.params.armed = False
        self.navigator = None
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
        self.navigator = Navigator(items, home, yaw, start)

    def step(self, gyro, accel, rotor_speeds, pose_position=None, pose_attitude=None,
             pose_variance=None) -> np.ndarray:
        """One control period: sensor samples in (K_s for the IMU), motor voltages out (V). pose_variance: an
        external pose's (6,) variances (position m^2 per K_E axis, roll, pitch, yaw rad^2), used unless
        EKF_EV_NOISE_MD = 1."""
        self._rebuild()
        self.last_gyro, self.last_accel = gyro, accel
        self.last_rotor_speeds = np.asarray(rotor_speeds, float)
        if pose_variance is not None and self.params["EKF_EV_NOISE_MD"] == 1:
            pose_variance = None
        ready = self.estimator.step(gyro, accel, pose_position, pose_attitude, pose_variance)
        if self.armed and self.navigator is not None and self.navigator.phase is Phase.LANDED:
            self.disarm()
        if not self.armed or not ready:
            return _MOTORS_OFF
        if self.navigator is None:
            return np.full(4, self.params["MOT_V_IDLE"])
        p, nav, est = self.params, self.navigator, self.estimator.out
        nav.update(est[_EST_POSITION], float(est[_EST_ATTITUDE, 2]), est[_EST_VELOCITY], self.dt, p["WPT_RADIUS"], p["WPT_LAMBDA"], p["WPT_YAW_TOL"],
                   p["LND_SPEED"], p["LND_DETECT_T"])
        self.target[:3] = nav.target
        self.target[3] = nav.target_yaw
        if self.mu is None:
            _reference_and_control(est, np.asarray(rotor_speeds, float), self.prefilter.state, self.target,
                                   self.memory.buffer, self._packed_control, self.out, self.dt)
        else:
            if not self.mu.started:
                self.mu.start(est, self.prefilter.state)
            _reference_and_mu_control(est, np.asarray(rotor_speeds, float), self.prefilter.state, self.target,
                                      self.memory.buffer, self.mu.state, self.mu.config, self._packed_control,
                                      self.out, self.dt)
        return self.out[OUT_VOLTS].copy()


_VOLTS_MAX = _CONTROL.start + backstepping.ControlConfig._fields.index("volts_max")
_MOTORS_OFF = np.zeros(4)
_MOTORS_OFF.flags.writeable = False

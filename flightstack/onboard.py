"""The on-board flight stack of one vehicle: estimator, navigator, prefilter and backstepping controller.

The SITL runner (or, later, real hardware) calls `step` every CONTROL_PERIOD with the sensor samples of
that period and applies the returned motor voltages until the next call. The controller sees only the
estimates, never the true state.
"""

from dataclasses import dataclass

import numpy as np

from flightstack.config import CONTROL_PERIOD, control_config, estimator_config, estimator_initial_std
from flightstack.control.backstepping import ControlMemory, control_step
from flightstack.estimation.estimator import Estimate, StateEstimator
from flightstack.guidance.prefilter import Prefilter
from flightstack.mission import MissionItem
from flightstack.navigator import Navigator, Phase
from flightstack.params import ParamRegistry


@dataclass
class ControlOutput:
    """What the controller decided this step (for logs and plots)."""

    volts: np.ndarray  # V, motors 1..4
    lift: float = 0.0  # f, N
    torque: np.ndarray = None  # T, N m
    attitude_ref: np.ndarray = None  # (phi_d, theta_d, psi_d)
    rotor_speed_ref: np.ndarray = None  # Omega_d, rad/s
    reference: np.ndarray = None  # prefilter state (3, 4): value, rate, accel of x, y, z, yaw


class FlightStack:
    def __init__(self, registry: ParamRegistry | None = None):
        self.params = registry or ParamRegistry()
        self.dt = CONTROL_PERIOD
        self._config_version = -1
        self._rebuild()
        self.estimator = StateEstimator(estimator_config(self.params), estimator_initial_std(self.params))
        self.prefilter = Prefilter(self.params["REF_TF_POS"], self.params["REF_TF_YAW"], self.dt)
        self.memory = ControlMemory()
        self.navigator: Navigator | None = None
        self.armed = False
        self.output = ControlOutput(volts=np.zeros(4))

    def _rebuild(self) -> None:
        if self._config_version == self.params.version:
            return
        self.control = control_config(self.params)
        if hasattr(self, "estimator"):
            self.estimator.config = estimator_config(self.params)
            self.prefilter.set_time_constants(self.params["REF_TF_POS"], self.params["REF_TF_YAW"])
        self._config_version = self.params.version

    @property
    def estimate(self) -> Estimate | None:
        return self.estimator.estimate

    @property
    def phase(self) -> Phase | None:
        return self.navigator.phase if self.navigator else None

    def arm(self) -> None:
        self.armed = True
        self.memory.reset()

    def disarm(self) -> None:
        self.armed = False
        self.memory.reset()

    def start_mission(self, items: list[MissionItem]) -> None:
        """Arm (if needed) and fly `items` from where the vehicle is. Needs a running estimator."""
        est = self.estimator.estimate
        if est is None:
            raise RuntimeError("no estimate yet: the positioning system has not been heard")
        if not self.armed:
            self.arm()
        self.navigator = Navigator(items, est.position, float(est.attitude[2]))
        self.prefilter.reset(est.position, float(est.attitude[2]))

    def step(self, gyro, accel, rotor_speeds, pose_position=None, pose_attitude=None) -> np.ndarray:
        """One control period: sensor samples in (K_s for the IMU), motor voltages out (V)."""
        self._rebuild()
        est = self.estimator.step(gyro, accel, pose_position, pose_attitude)
        if not self.armed or est is None:
            self.output = ControlOutput(volts=np.zeros(4))
            return self.output.volts
        if self.navigator is None or self.navigator.phase is Phase.LANDED:
            self.disarm()
            self.output = ControlOutput(volts=np.zeros(4))
            return self.output.volts
        p = self.params
        self.navigator.update(est.position, float(est.attitude[2]), est.velocity, self.dt, p["WPT_RADIUS"],
                              p["WPT_LAMBDA"], p["WPT_YAW_TOL"], p["LND_SPEED"], p["LND_DETECT_T"])
        ref = self.prefilter.step(self.navigator.target, self.navigator.target_yaw)
        m = self.memory
        volts, lift, torque, att_ref, speed_ref, speed_ref_rate = control_step(
            est.position, est.velocity, est.attitude, est.attitude_rate, np.asarray(rotor_speeds, float),
            ref[0, :3].copy(), ref[1, :3].copy(), ref[2, :3].copy(), ref[:, 3].copy(),
            m.speed_ref, m.speed_ref_rate, m.volts, self.dt, self.control)
        m.speed_ref, m.speed_ref_rate, m.volts = speed_ref, speed_ref_rate, volts
        self.output = ControlOutput(volts, lift, torque, att_ref, speed_ref, ref.copy())
        return volts

"""The tuning panel's step-test helper, as a state machine with time passed in (no sockets).

A test holds the vehicle where it is with OFFBOARD position setpoints (streamed by the caller at
SETPOINT_HZ; OFFBOARD needs a fresh stream before the mode switch), steps one axis (x, y, z in m or yaw in
rad, K_E) after LEAD_S, records for `record_s`, and then measures the response with
groundstation.step_response. The response is the whole loop the pilot flies: the vehicle's reference
prefilter and its controller, against the raw step sent.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.ned import enu_to_ned, euler_enu_to_ned
from groundstation.step_response import StepMetrics, analyse_step

AXES = ("x", "y", "z", "yaw")
SETPOINT_HZ = 20.0
LEAD_S = 2.0  # OFFBOARD at the start point before the step: the mode switch settles
MODE_REQUEST_AFTER_S = 0.3  # first setpoints, then DO_SET_MODE OFFBOARD
#: SET_POSITION_TARGET_LOCAL_NED type_mask: position and yaw used; velocity, acceleration, yaw rate ignored.
POSITION_AND_YAW = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                    | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


def position_target_message(mav, system_id: int, position_enu, yaw_enu: float, time_boot_ms: int = 0):
    """SET_POSITION_TARGET_LOCAL_NED for a K_E position (m) and ENU yaw (rad)."""
    n, e, d = enu_to_ned(position_enu)
    yaw = euler_enu_to_ned(0.0, 0.0, yaw_enu)[2]
    return mav.set_position_target_local_ned_encode(time_boot_ms & 0xFFFFFFFF, system_id, 1, M.MAV_FRAME_LOCAL_NED,
                                                    POSITION_AND_YAW, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0)


@dataclass
class StepTest:
    axis: str  # one of AXES
    size: float  # m, or rad for yaw
    start_position: np.ndarray  # m, K_E: where the vehicle is held before the step
    start_yaw: float  # rad, ENU
    started_s: float  # ground-station clock
    record_s: float = 8.0
    phase: str = "lead"  # lead -> stepped -> done (or aborted)
    step_vehicle_s: float | None = None  # vehicle time of the step (its last telemetry time when sent)
    mode_requested: bool = False
    note: str = ""
    metrics: StepMetrics | None = None
    _stepped_s: float = field(default=math.nan, repr=False)

    def __post_init__(self):
        if self.axis not in AXES:
            raise ValueError(f"axis must be one of {AXES}")
        if self.size == 0 or not math.isfinite(self.size):
            raise ValueError("step size must be finite and non-zero")
        self.start_position = np.asarray(self.start_position, float).copy()

    @property
    def active(self) -> bool:
        return self.phase in ("lead", "stepped")

    def setpoint(self) -> tuple[np.ndarray, float]:
        """(position m K_E, yaw rad ENU) to stream now."""
        position, yaw = self.start_position.copy(), self.start_yaw
        if self.phase != "lead":
            if self.axis == "yaw":
                yaw += self.size
            else:
                position[AXES.index(self.axis)] += self.size
        return position, yaw

    def wants_mode_request(self, now_s: float) -> bool:
        """True once, MODE_REQUEST_AFTER_S into the lead: time to send DO_SET_MODE OFFBOARD."""
        if self.phase == "lead" and not self.mode_requested and now_s - self.started_s >= MODE_REQUEST_AFTER_S:
            self.mode_requested = True
            return True
        return False

    def advance(self, now_s: float, vehicle_time_s: float) -> None:
        """Step after LEAD_S, stop recording after record_s more."""
        if self.phase == "lead" and now_s - self.started_s >= LEAD_S:
            self.phase, self.step_vehicle_s, self._stepped_s = "stepped", vehicle_time_s, now_s
        elif self.phase == "stepped" and now_s - self._stepped_s >= self.record_s:
            self.phase = "done"

    def abort(self, why: str) -> None:
        self.phase, self.note = "aborted", why

    def response(self, series: dict) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(t, y, initial, target) of the stepped axis from the vehicle's telemetry series, t in vehicle time."""
        if self.axis == "yaw":
            samples = list(series["attitude"])
            t = np.array([s[0] for s in samples])
            y = self.start_yaw + np.unwrap(np.array([s[1][2] for s in samples]) - self.start_yaw)
            initial = self.start_yaw
        else:
            k = AXES.index(self.axis)
            samples = list(series["position"])
            t = np.array([s[0] for s in samples])
            y = np.array([s[1][k] for s in samples])
            initial = float(self.start_position[k])
        return t, y, initial, initial + self.size

    def analyse(self, series: dict, band: float = 0.05) -> StepMetrics:
        """Rise time, overshoot and settling time of the recorded response."""
        t, y, initial, target = self.response(series)
        keep = t >= self.step_vehicle_s - LEAD_S / 2
        self.metrics = analyse_step(t[keep], y[keep], self.step_vehicle_s, initial, target, band)
        return self.metrics

"""A formation plan flown over the ground station's link: formation.executor's plain values to and from MAVLink.

`LinkedFormation` reads each vehicle's state (groundstation.vehicle_state: already in K_E) and its REF_TF_POS (the
parameter client's last PARAM_VALUE) into the executor's reports, and sends its actions through the vehicle's
clients: modes, arming, take-off, landing and the telemetry rate as COMMAND_LONG (the command client: COMMAND_ACK
tracked, a refusal handed back to the executor), the parameter through the parameter client, setpoints as
SET_POSITION_TARGET_LOCAL_NED stamped with the vehicle's own time_boot_ms. The Formation tab and
`quadstack formation run` both fly with it.
"""

import math

from pymavlink.dialects.v20 import common as M

from formation.executor import (
    TF_PARAM,
    Arm,
    FormationExecutor,
    Land,
    ReadParam,
    SetMode,
    SetParam,
    Setpoint,
    StreamPositions,
    TakeOff,
    VehicleReport,
)
from frames.ned import enu_to_ned
from groundstation.link import Vehicle

PX4_MODES = {"OFFBOARD": (6, 0), "HOLD": (4, 3)}  # PX4 main mode, sub-mode (custom_mode bits 16-23, 24-31)
#: SET_POSITION_TARGET_LOCAL_NED type_mask: position and velocity used; acceleration, yaw and yaw rate ignored.
POSITION_AND_VELOCITY = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


def report(vehicle: Vehicle) -> VehicleReport:
    """What the executor needs of a vehicle, from the ground station's view of it."""
    s = vehicle.state
    tf = vehicle.params.values.get(TF_PARAM)
    return VehicleReport(time_s=s.time_boot_ms / 1000.0 if s.pose_updates else None, position=s.position,
                         velocity=s.velocity, armed=s.armed, mode=s.mode, in_air=s.landed == "in air",
                         ready=s.prearm_ok, tf_pos=None if tf is None else tf.value)


def setpoint_message(mav: M.MAVLink, setpoint: Setpoint, time_boot_ms: int = 0):
    """SET_POSITION_TARGET_LOCAL_NED (position and velocity, LOCAL_NED) for a setpoint in K_E."""
    n, e, d = enu_to_ned(setpoint.position)
    vn, ve, vd = enu_to_ned(setpoint.velocity)
    return mav.set_position_target_local_ned_encode(time_boot_ms & 0xFFFFFFFF, setpoint.system_id, 1,
                                                    M.MAV_FRAME_LOCAL_NED, POSITION_AND_VELOCITY, n, e, d, vn, ve, vd,
                                                    0, 0, 0, 0, 0)


class LinkedFormation:
    """Flies `executor` with `vehicles` ({system id: groundstation.link.Vehicle}); `step` after each poll."""

    def __init__(self, executor: FormationExecutor, vehicles: dict[int, Vehicle]):
        self.executor, self.vehicles = executor, vehicles

    def step(self, now_s: float) -> None:
        """Hand the executor every heard vehicle's report and send what it returns; now_s: the clients' clock."""
        reports = {s: report(self.vehicles[s]) for s in self.executor.system_ids if s in self.vehicles}
        for action in self.executor.update(reports):
            self.send(action, now_s)

    def abort(self, reason: str, now_s: float) -> None:
        """Every vehicle to HOLD now."""
        self.executor.abort(reason)
        self.step(now_s)

    def send(self, action, now_s: float) -> None:
        v = self.vehicles.get(action.system_id)
        if v is None:
            return
        if isinstance(action, Setpoint):
            v.send(setpoint_message(v.mav, action, v.state.time_boot_ms))
        elif isinstance(action, SetMode):
            self._command(v, M.MAV_CMD_DO_SET_MODE, [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *PX4_MODES[action.mode]],
                          now_s, action.mode)
        elif isinstance(action, Arm):
            self._command(v, M.MAV_CMD_COMPONENT_ARM_DISARM, [1], now_s, "arming")
        elif isinstance(action, TakeOff):  # a height below home's altitude is relative (the vehicle's rule)
            self._command(v, M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, math.nan, math.nan, action.height], now_s,
                          "take-off")
        elif isinstance(action, Land):
            self._command(v, M.MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, 0], now_s, "landing")
        elif isinstance(action, StreamPositions):
            self._command(v, M.MAV_CMD_SET_MESSAGE_INTERVAL, [M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / action.hz],
                          now_s, "LOCAL_POSITION_NED rate")
        elif isinstance(action, ReadParam):
            v.send(v.mav.param_request_read_encode(action.system_id, 1, action.name.encode("ascii"), -1))
        elif isinstance(action, SetParam):
            v.params.set(action.name, action.value, now_s, lambda ok, why, s=action.system_id, a=action: None if ok
                         else self.executor.refused(s, a.name, why))
        else:
            raise TypeError(f"not an executor action: {action!r}")

    def _command(self, vehicle: Vehicle, command: int, params: list, now_s: float, what: str) -> None:
        def answered(result, text, s=vehicle.state.system_id):
            if result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS):
                self.executor.refused(s, what, text)
        vehicle.commands.command(command, params, now_s, answered)

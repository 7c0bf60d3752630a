"""Attitude streams: ATTITUDE and ATTITUDE_QUATERNION, the estimate in NED / FRD."""

from typing import TYPE_CHECKING

from flightstack.mavlink.telemetry.timestamps import time_boot_ms
from frames.ned import euler_enu_to_ned, flu_to_frd, quat_enu_to_ned
from frames.rotations import quat_from_euler

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


def attitude(ep: "VehicleEndpoint"):
    est = ep.stack.estimate
    if est is None:
        return None
    roll, pitch, yaw = euler_enu_to_ned(*est.attitude)
    rates = flu_to_frd(est.omega)
    return ep.mav.attitude_encode(time_boot_ms(ep), roll, pitch, yaw, *rates)


def attitude_quaternion(ep: "VehicleEndpoint"):
    est = ep.stack.estimate
    if est is None:
        return None
    q = quat_enu_to_ned(quat_from_euler(*est.attitude))
    rates = flu_to_frd(est.omega)
    return ep.mav.attitude_quaternion_encode(time_boot_ms(ep), *q, *rates, [0.0, 0.0, 0.0, 0.0])

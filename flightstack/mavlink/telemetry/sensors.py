"""Sensor and estimator streams: HIGHRES_IMU and ESTIMATOR_STATUS."""

from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.telemetry.timestamps import time_usec
from frames.ned import flu_to_frd

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


def highres_imu(ep: "VehicleEndpoint"):
    """The IMU's last samples rotated into the body frame (FRD); specific force, -g on z at rest."""
    st = ep.stack
    if st.last_gyro is None:
        return None
    mount = st.estimator.mount_rot
    gyro = flu_to_frd(mount @ st.last_gyro)
    accel = flu_to_frd(mount @ st.last_accel)
    return ep.mav.highres_imu_encode(time_usec(ep), *accel, *gyro, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111)


def estimator_status(ep: "VehicleEndpoint"):
    st = ep.stack.estimator.state
    if st is None:
        return None
    pos_var = np.diag(st.p2)[6:9]
    flags = (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
             | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_VERT_ABS)
    if ep.commander.pose_age_s() > ep.stack.params["FS_POS_TIMEOUT"]:
        flags |= M.ESTIMATOR_GPS_GLITCH
    return ep.mav.estimator_status_encode(time_usec(ep), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                          float(np.sqrt(pos_var[0] + pos_var[1])), float(np.sqrt(pos_var[2])))

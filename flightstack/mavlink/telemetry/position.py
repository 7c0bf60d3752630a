"""Position streams: LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION, GPS_GLOBAL_ORIGIN and
VFR_HUD. Global positions come from the endpoint's GeoOrigin; the local frame shares K_E's origin."""

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.home import home_height, home_point
from flightstack.mavlink.numbers import INT16, INT32, UINT16, clamped, wrapped
from flightstack.mavlink.telemetry.timestamps import time_boot_ms, time_usec
from frames.ned import enu_to_ned, euler_enu_to_ned

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


def local_position(ep: "VehicleEndpoint"):
    est = ep.stack.estimate
    if est is None:
        return None
    p, v = enu_to_ned(est.position), enu_to_ned(est.velocity)
    return ep.mav.local_position_ned_encode(time_boot_ms(ep), *p, *v)


def global_position(ep: "VehicleEndpoint"):
    est = ep.stack.estimate
    if est is None:
        return None
    lat, lon, alt = ep.origin.to_global(est.position)
    home_z = home_height(ep.commander)
    v = enu_to_ned(est.velocity)
    hdg = wrapped(math.degrees(euler_enu_to_ned(*est.attitude)[2]) * 100, 36000)
    return ep.mav.global_position_int_encode(
        time_boot_ms(ep), clamped(lat * 1e7, *INT32, 0, round), clamped(lon * 1e7, *INT32, 0, round),
        clamped(alt * 1000, *INT32, 0, round), clamped((est.position[2] - home_z) * 1000, *INT32, 0, round),
        *(clamped(x * 100, *INT16, 0) for x in v), hdg)


def gps_raw(ep: "VehicleEndpoint"):
    """The positioning system presented as a 3D fix: the estimate's position, with NO_FIX while the
    positioning system is silent."""
    est = ep.stack.estimate
    if est is None:
        return None
    fresh = ep.commander.pose_age_s() <= ep.stack.params["FS_POS_TIMEOUT"]
    lat, lon, alt = ep.origin.to_global(est.position)
    v = est.velocity
    speed = float(np.hypot(v[0], v[1]))
    cog = wrapped(math.degrees(math.atan2(v[0], v[1])) * 100, 36000) if speed > 0.05 else 65535
    return ep.mav.gps_raw_int_encode(time_usec(ep), M.GPS_FIX_TYPE_3D_FIX if fresh else M.GPS_FIX_TYPE_NO_FIX,
                                     clamped(lat * 1e7, *INT32, 0, round), clamped(lon * 1e7, *INT32, 0, round),
                                     clamped(alt * 1000, *INT32, 0, round), 1, 1,
                                     clamped(speed * 100, 0, 65534, 65535), cog, 255)


def home_position(ep: "VehicleEndpoint"):
    home = home_point(ep.commander)
    if home is None:
        return None
    lat, lon, alt = ep.origin.to_global(home)
    local = enu_to_ned(home)
    q = [1.0, 0.0, 0.0, 0.0]
    return ep.mav.home_position_encode(clamped(lat * 1e7, *INT32, 0, round), clamped(lon * 1e7, *INT32, 0, round),
                                       clamped(alt * 1000, *INT32, 0, round), *local, q, 0, 0, 0, time_usec(ep))


def gps_global_origin(ep: "VehicleEndpoint"):
    o = ep.origin
    return ep.mav.gps_global_origin_encode(round(o.lat_deg * 1e7), round(o.lon_deg * 1e7), round(o.alt_m * 1000),
                                           time_usec(ep))


def vfr_hud(ep: "VehicleEndpoint"):
    est = ep.stack.estimate
    if est is None:
        return None
    v = est.velocity
    hdg = wrapped(math.degrees(euler_enu_to_ned(*est.attitude)[2]), 360)
    vmax = ep.stack.params["MOT_V_MAX"]
    throttle = clamped(100 * float(np.mean(ep.stack.output.volts)) / vmax, *UINT16, 0) if ep.stack.armed else 0
    alt_msl = ep.origin.alt_m + float(est.position[2])
    return ep.mav.vfr_hud_encode(0.0, float(np.hypot(v[0], v[1])), hdg, throttle, alt_msl, float(v[2]))

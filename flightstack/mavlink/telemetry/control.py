"""Control streams: the setpoints the controller tracks (POSITION_TARGET_LOCAL_NED, ATTITUDE_TARGET), the
measured thrust (NAMED_VALUE_FLOAT THR_MEAS) and the motor outputs (SERVO_OUTPUT_RAW, ACTUATOR_OUTPUT_STATUS)."""

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.numbers import clamped
from flightstack.mavlink.telemetry.timestamps import time_boot_ms, time_usec
from frames.ned import enu_to_ned, euler_enu_to_ned, quat_enu_to_ned
from frames.rotations import quat_from_euler

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


def position_target(ep: "VehicleEndpoint"):
    """The reference the controller tracks now (the prefilter's output: position, velocity and
    acceleration, and yaw), as PX4 reports its setpoint; nothing while no flight is commanded."""
    if not ep.stack.armed or ep.stack.navigator is None:
        return None
    ref = ep.stack.prefilter.state
    p, v, a = enu_to_ned(ref[0, :3]), enu_to_ned(ref[1, :3]), enu_to_ned(ref[2, :3])
    yaw = euler_enu_to_ned(0.0, 0.0, float(ref[0, 3]))[2]
    mask = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    return ep.mav.position_target_local_ned_encode(time_boot_ms(ep), M.MAV_FRAME_LOCAL_NED, mask, *p, *v, *a,
                                                   yaw, 0.0)


def attitude_target(ep: "VehicleEndpoint"):
    """The attitude reference of the position loop (phi_d, theta_d, psi_d) and the commanded lift f as
    a fraction of max_lift (MAVLink's normalised thrust); body-rate fields unused. In flight only."""
    if not ep.stack.armed or ep.stack.navigator is None:
        return None
    out = ep.stack.output
    q = quat_enu_to_ned(quat_from_euler(*out.attitude_ref))
    mask = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    return ep.mav.attitude_target_encode(time_boot_ms(ep), mask, q, 0.0, 0.0, 0.0, out.lift / ep.stack.max_lift)


def measured_thrust(ep: "VehicleEndpoint"):
    """NAMED_VALUE_FLOAT "THR_MEAS": the lift b sum(Omega^2) of the measured rotor speeds, normalised
    like ATTITUDE_TARGET's thrust, so a ground station can plot commanded against achieved thrust."""
    if not ep.stack.armed:
        return None
    return ep.mav.named_value_float_encode(time_boot_ms(ep), b"THR_MEAS", ep.stack.measured_lift / ep.stack.max_lift)


def servo_output_raw(ep: "VehicleEndpoint"):
    """The four motor voltages as PWM, 1000 us at 0 V to 2000 us at MOT_V_MAX."""
    volts = ep.stack.output.volts
    vmax = ep.stack.params["MOT_V_MAX"]
    pwm = [clamped(1000 + 1000 * u / vmax, 1000, 2000, 1000) for u in volts] + [0] * 4
    return ep.mav.servo_output_raw_encode(time_usec(ep) & 0xFFFFFFFF, 0, *pwm)


def actuator_output_status(ep: "VehicleEndpoint"):
    """The four motor voltages (V)."""
    volts = [float(u) for u in ep.stack.output.volts] + [0.0] * 28
    return ep.mav.actuator_output_status_encode(time_usec(ep), 0b1111, volts)

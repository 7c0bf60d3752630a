"""PX4's custom_mode layout, which MAVSDK and MAVProxy decode for a vehicle that says it is PX4:
bits 16-23 the main mode, bits 24-31 the AUTO sub-mode (MAVSDK core/px4_custom_mode.h)."""

from pymavlink.dialects.v20 import common as mavlink

from flightstack.commander import Mode

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

_TO_PX4 = {
    Mode.HOLD: (MAIN_AUTO, SUB_LOITER),
    Mode.TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    Mode.MISSION: (MAIN_AUTO, SUB_MISSION),
    Mode.LAND: (MAIN_AUTO, SUB_LAND),
    Mode.RTL: (MAIN_AUTO, SUB_RTL),
    Mode.OFFBOARD: (MAIN_OFFBOARD, 0),
}
_FROM_PX4 = {v: k for k, v in _TO_PX4.items()}


def custom_mode(mode: Mode) -> int:
    main, sub = _TO_PX4[mode]
    return (main << 16) | (sub << 24)


def base_mode(armed: bool) -> int:
    """CUSTOM_MODE_ENABLED plus the flags PX4 reports for its auto modes; SAFETY_ARMED when armed."""
    flags = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
             | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    return flags | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)


def mode_from_px4(main: int, sub: int) -> Mode | None:
    """The mode for DO_SET_MODE's (main, sub), or None for modes this vehicle cannot fly (manual ones:
    there is no stick input)."""
    if main == MAIN_OFFBOARD:
        return Mode.OFFBOARD
    if main == MAIN_AUTO and sub == SUB_READY:
        return Mode.HOLD
    return _FROM_PX4.get((main, sub))

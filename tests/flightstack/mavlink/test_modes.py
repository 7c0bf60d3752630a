"""PX4's custom_mode layout (flightstack/mavlink/modes.py), checked against pymavlink's PX4 decoder, which
MAVProxy uses: every mode this vehicle flies reads back as itself, manual modes are refused."""

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from flightstack.commander import Mode
from flightstack.mavlink import modes

PX4_NAMES = {Mode.HOLD: "LOITER", Mode.TAKEOFF: "TAKEOFF", Mode.MISSION: "MISSION", Mode.LAND: "LAND",
             Mode.RTL: "RTL", Mode.OFFBOARD: "OFFBOARD"}


@pytest.mark.parametrize("mode", list(Mode))
def test_every_mode_encodes_as_pymavlink_decodes_px4_and_decodes_back(mode):
    custom = modes.custom_mode(mode)
    assert custom & 0xFFFF == 0
    assert mavutil.interpret_px4_mode(modes.base_mode(False), custom) == PX4_NAMES[mode]
    assert modes.mode_from_px4((custom >> 16) & 0xFF, (custom >> 24) & 0xFF) is mode


def test_hold_is_auto_loiter_in_bits_16_to_31():
    assert modes.custom_mode(Mode.HOLD) == (modes.MAIN_AUTO << 16) | (modes.SUB_LOITER << 24) == 0x03040000


def test_base_mode_says_custom_mode_and_armed_only_when_armed():
    for armed in (False, True):
        base = modes.base_mode(armed)
        assert base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and base & M.MAV_MODE_FLAG_AUTO_ENABLED
        assert bool(base & M.MAV_MODE_FLAG_SAFETY_ARMED) is armed
        assert not base & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED


def test_manual_and_unknown_modes_are_none_auto_ready_is_hold_offboard_takes_any_sub_mode():
    for main in (modes.MAIN_MANUAL, modes.MAIN_ALTCTL, modes.MAIN_POSCTL, modes.MAIN_ACRO, modes.MAIN_STABILIZED, 0, 9):
        assert modes.mode_from_px4(main, 0) is None
    assert modes.mode_from_px4(modes.MAIN_AUTO, 9) is None
    assert modes.mode_from_px4(modes.MAIN_AUTO, modes.SUB_READY) is Mode.HOLD
    assert modes.mode_from_px4(modes.MAIN_OFFBOARD, 7) is Mode.OFFBOARD

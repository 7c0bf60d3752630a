"""The commander flown over MAVLink, in process: a `SitlVehicle` (world, flight stack, commander, endpoint)
driven by a ground station written here that packs MAVLink 2 into `endpoint.receive` and parses
`endpoint.outbox`. Time is simulated (100 steps = 1 s): the failsafe timeouts below are simulated seconds,
and the tests run far faster than real time.
"""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import POSITION_ONLY, STEPS_PER_S, Rig, upload_mission

from frames.ned import GeoOrigin, enu_to_ned, euler_enu_to_ned
from sim.battery import BatterySpec

NAN = math.nan
MAIN_AUTO, MAIN_POSCTL, MAIN_OFFBOARD = 4, 3, 6
SUB_TAKEOFF, SUB_LOITER, SUB_RTL, SUB_LAND = 2, 3, 5, 6


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def px4_mode(msg) -> tuple[int, int]:
    return (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF


def armed_flag(msg) -> bool:
    return bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def take_off(rig: Rig, ground_s: float = 3.0) -> None:
    """3 s on the ground, NAV_TAKEOFF to MIS_TAKEOFF_ALT, then 2 s of HOLD at the top."""
    rig.run(ground_s)
    assert rig.acks(rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN), M.MAV_CMD_NAV_TAKEOFF) == [
        M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: rig.commander.mode.value == "HOLD", 15, "take-off done")
    rig.run(2.0)


def reposition(rig: Rig, east: float, north: float) -> list:
    """DO_REPOSITION as COMMAND_INT (lat/lon in 1e-7 deg: COMMAND_LONG's float32 would lose ~0.3 m)."""
    lat, lon, _ = GeoOrigin().to_global(np.array([east, north, 0.0]))
    return rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 0, 0, NAN,
                           round(lat * 1e7), round(lon * 1e7), NAN)


def first(items, predicate):
    return next((x for x in items if predicate(x)), None)


# ----- pre-arm checks -----

def test_arming_is_refused_without_positioning_and_before_convergence_then_accepted(rig):
    """Before the first positioning sample ARM gets COMMAND_ACK DENIED and a STATUSTEXT naming the reason
    ("no positioning received"). With ARM_ATT_STD tightened to 0.003 rad (the default 0.035 rad is met
    after the first pose sample, 0.03 s: EKF1's attitude std falls from EKF1_P0_ATT = 5 deg to 0.66 deg in
    one update), ARM at 0.2 s is DENIED as "estimator not converged" (attitude std measured 0.23 deg),
    and at 3 s (std 0.0020 rad) it is ACCEPTED: HEARTBEAT then carries SAFETY_ARMED and home is set."""
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_DENIED]
    assert any(s == M.MAV_SEVERITY_WARNING and "no positioning received" in text for _, s, text in rig.texts())
    assert not rig.stack.armed

    rig.set_param("ARM_ATT_STD", 0.003)
    rig.run(0.2)
    since = rig.t
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_DENIED]
    assert any("estimator not converged" in text for _, _, text in rig.texts(since)), rig.texts(since)
    assert not rig.stack.armed

    rig.run(2.8)
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED]
    rig.run(1.1)
    assert rig.stack.armed and armed_flag(rig.heartbeat())
    assert rig.commander.home is not None


def test_arming_is_refused_while_external_positioning_is_selected_but_silent(rig):
    """With POS_SOURCE = 1 and no VISION_POSITION_ESTIMATE yet, 3 s on the ground do not make the vehicle
    armable (the built-in positioning system is not used): DENIED, "no positioning received". SYS_STATUS
    meanwhile reports the GPS and PREARM_CHECK sensors unhealthy."""
    rig.set_param("POS_SOURCE", 1)
    rig.run(3.0)
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_DENIED]
    assert any("no positioning received" in text for _, _, text in rig.texts(rig.t - 0.01))
    health = rig.of("SYS_STATUS")[-1][1].onboard_control_sensors_health
    assert not health & M.MAV_SYS_STATUS_SENSOR_GPS and not health & M.MAV_SYS_STATUS_PREARM_CHECK


# ----- take-off and landing -----

def test_takeoff_climbs_to_mis_takeoff_alt_then_lands_and_disarms_by_itself(rig):
    """MIS_TAKEOFF_ALT = 1.2 (PARAM_SET), then NAV_TAKEOFF with param7 NaN: the vehicle arms itself, the
    mode goes TAKEOFF (AUTO.TAKEOFF) then HOLD (AUTO.LOITER), EXTENDED_SYS_STATE goes TAKEOFF then IN_AIR,
    and the true height above home settles within 5 cm of 1.2 m (measured 1.193 m 5 s after the climb).
    NAV_LAND: LANDING, then ON_GROUND, the stack disarms itself (no DISARM sent) and HEARTBEAT drops
    SAFETY_ARMED; the vehicle stands on the floor (measured: disarmed 7 s after NAV_LAND)."""
    rig.set_param("MIS_TAKEOFF_ALT", 1.2)
    rig.run(3.0)
    start = rig.t
    reply = rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert rig.acks(reply, M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_ACCEPTED]
    home = rig.commander.home.copy()
    rig.run_until(lambda: rig.commander.mode.value == "HOLD", 15, "HOLD after the climb")
    rig.run(5.0)
    height = rig.true_pos[2] - home[2]
    assert height == pytest.approx(1.2, abs=0.05)

    modes = [px4_mode(m) for _, m in rig.of("HEARTBEAT", start)]
    assert (MAIN_AUTO, SUB_TAKEOFF) in modes and modes[-1] == (MAIN_AUTO, SUB_LOITER)
    assert modes.index((MAIN_AUTO, SUB_TAKEOFF)) < modes.index((MAIN_AUTO, SUB_LOITER))
    landed = [m.landed_state for _, m in rig.of("EXTENDED_SYS_STATE", start)]
    assert M.MAV_LANDED_STATE_TAKEOFF in landed and landed[-1] == M.MAV_LANDED_STATE_IN_AIR
    assert landed.index(M.MAV_LANDED_STATE_TAKEOFF) < landed.index(M.MAV_LANDED_STATE_IN_AIR)
    texts = [text for _, _, text in rig.texts(start)]
    assert texts.index("mode TAKEOFF") < texts.index("mode HOLD")

    land_at = rig.t
    assert rig.acks(rig.command(M.MAV_CMD_NAV_LAND), M.MAV_CMD_NAV_LAND) == [M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: not rig.stack.armed, 15, "disarmed after landing")
    rig.run(1.1)
    landed = [m.landed_state for _, m in rig.of("EXTENDED_SYS_STATE", land_at)]
    assert M.MAV_LANDED_STATE_LANDING in landed and landed[-1] == M.MAV_LANDED_STATE_ON_GROUND
    assert landed.index(M.MAV_LANDED_STATE_LANDING) < landed.index(M.MAV_LANDED_STATE_ON_GROUND)
    assert (MAIN_AUTO, SUB_LAND) in [px4_mode(m) for _, m in rig.of("HEARTBEAT", land_at)]
    assert not armed_flag(rig.heartbeat())
    assert rig.true_pos[2] == pytest.approx(home[2], abs=0.01)


# ----- return to launch -----

def test_rtl_from_2_m_away_returns_over_home_and_lands_within_10_cm(rig):
    """Hovering 2 m east of home (DO_REPOSITION), NAV_RETURN_TO_LAUNCH: mode AUTO.RTL, the vehicle passes
    over home (within 10 cm horizontally) while still at least 0.8 m up, then lands and disarms with its
    true position within 10 cm of home (measured: 1.9 cm, disarmed 8.3 s after the command)."""
    take_off(rig)
    home = rig.commander.home.copy()
    assert rig.acks(reposition(rig, home[0] + 2.0, home[1]), M.MAV_CMD_DO_REPOSITION) == [M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: abs(rig.true_pos[0] - home[0] - 2.0) < 0.05, 20, "2 m away")
    rig.run(2.0)
    assert np.linalg.norm(rig.true_pos[:2] - home[:2]) == pytest.approx(2.0, abs=0.1)

    start = rig.t
    assert rig.acks(rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH), M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == [
        M.MAV_RESULT_ACCEPTED]
    over_home_high = False
    while rig.stack.armed and rig.t < start + 30:
        rig.step()
        p = rig.true_pos
        over_home_high |= bool(np.linalg.norm(p[:2] - home[:2]) < 0.1 and p[2] - home[2] > 0.8)
    assert not rig.stack.armed, "still armed 30 s after RTL"
    assert over_home_high
    assert (MAIN_AUTO, SUB_RTL) in [px4_mode(m) for _, m in rig.of("HEARTBEAT", start)]
    assert np.linalg.norm(rig.true_pos[:2] - home[:2]) < 0.10
    assert rig.true_pos[2] == pytest.approx(home[2], abs=0.01)


def test_rtl_while_armed_on_the_ground_does_not_fly_away_from_home(tmp_path):
    """Spawned at K_E (1.5, 0), armed (idling on the floor) for 1 s, then NAV_RETURN_TO_LAUNCH: home is
    where it stands, so the vehicle must stay within 0.3 m of home (refusing RTL, or landing in place, both
    fit). Measured: ACCEPTED, it climbs to 1.13 m, flies to K_E (0.00, 0.00) -- 1.5 m away, the prefilter's
    never-reset initial state -- and back, and lands and disarms 11.6 s later."""
    rig = Rig(tmp_path, spawn_xy=(1.5, 0.0))
    try:
        rig.run(3.0)
        assert rig.acks(rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), M.MAV_CMD_COMPONENT_ARM_DISARM) == [
            M.MAV_RESULT_ACCEPTED]
        rig.run(1.0)
        home = rig.commander.home.copy()
        rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        farthest = 0.0
        for _ in range(20 * STEPS_PER_S):
            rig.step()
            farthest = max(farthest, float(np.linalg.norm(rig.true_pos[:2] - home[:2])))
        assert farthest < 0.3
    finally:
        rig.close()


def test_mission_from_the_ground_flies_its_first_leg_from_above_the_take_off_point(tmp_path):
    """Spawned at K_E (1.5, 0): mission take-off 1 m, waypoint 1.5 m north of the vehicle (yaw 90 deg, east,
    so no turn), land there; MISSION_START from the ground. The first leg must run from above the take-off
    point straight north: true x within 0.3 m of 1.5 throughout. Measured: the plan's first leg starts at
    K_E (0, 0, 1.08) (the prefilter's never-reset initial state) and the vehicle, cutting the corner, veers
    to (0.42, 0.39) -- 1.08 m off the line -- before reaching the waypoint; in `quadstack sitl` every vehicle
    of the spawn grid would head for the room's centre."""
    rig = Rig(tmp_path, spawn_xy=(1.5, 0.0))
    try:
        rig.run(3.0)
        local = M.MAV_FRAME_LOCAL_NED
        items = [
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 1.0),
            (local, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 90.0, 15_000, 15_000, -1.08),
            (local, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, 15_000, 15_000, 0),
        ]
        assert upload_mission(rig, items) == M.MAV_MISSION_ACCEPTED
        assert rig.acks(rig.command(M.MAV_CMD_MISSION_START, 0, 0), M.MAV_CMD_MISSION_START) == [
            M.MAV_RESULT_ACCEPTED]
        worst = 0.0
        while rig.stack.armed and rig.t < 60:
            rig.step()
            worst = max(worst, abs(rig.true_pos[0] - 1.5))
        assert worst < 0.3
        assert np.linalg.norm(rig.true_pos[:2] - [1.5, 1.5]) < 0.1
    finally:
        rig.close()


# ----- ground-station link loss -----

def _gcs_failsafe_rig(rig: Rig) -> None:
    rig.set_param("FS_GCS_TIMEOUT", 2.0)
    rig.set_param("FS_GCS_HOLD_T", 3.0)
    take_off(rig)


def test_gcs_heartbeat_loss_holds_after_2_s_and_lands_after_5_s(rig):
    """FS_GCS_TIMEOUT = 2 s, FS_GCS_HOLD_T = 3 s. Heartbeats stop as a 2 m DO_REPOSITION starts: 2 s
    (simulated) after the last heartbeat a STATUSTEXT of severity <= CRITICAL announces the hold, HEARTBEAT
    reports MAV_STATE_CRITICAL and the vehicle stops short of the 2 m point; 5 s after the last heartbeat the
    mode becomes LAND (AUTO.LAND) and the vehicle lands and disarms where it held. Both deadlines within
    one control period plus 0.1 s; measured 2.01 s and 5.01 s."""
    _gcs_failsafe_rig(rig)
    home = rig.commander.home.copy()
    rig.run_until(lambda: rig.just_sent_heartbeat, 1.1, "a heartbeat")
    rig.heartbeats = False
    last = rig.last_heartbeat_t
    reposition(rig, home[0] + 2.0, home[1])

    rig.run_until(lambda: rig.commander.failsafe is not None, 3.0, "link-loss failsafe")
    hold_text = first(rig.texts(last), lambda x: "ground station lost" in x[2])
    assert hold_text is not None and hold_text[1] <= M.MAV_SEVERITY_CRITICAL and "hold" in hold_text[2]
    assert 2.0 <= hold_text[0] - last <= 2.1
    assert rig.commander.mode.value == "HOLD"
    rig.run(1.1)
    assert rig.heartbeat().system_status == M.MAV_STATE_CRITICAL

    rig.run_until(lambda: rig.commander.mode.value == "LAND", 3.5, "LAND")
    land_text = first(rig.texts(last), lambda x: "landing" in x[2])
    assert land_text is not None and land_text[1] <= M.MAV_SEVERITY_CRITICAL
    assert 5.0 <= land_text[0] - last <= 5.1
    held_at = rig.true_pos
    assert held_at[0] - home[0] < 1.5  # the reposition was cut short
    rig.run(1.1)
    assert px4_mode(rig.heartbeat()) == (MAIN_AUTO, SUB_LAND)
    rig.run_until(lambda: not rig.stack.armed, 15, "disarmed")
    assert rig.true_pos[2] == pytest.approx(home[2], abs=0.01)
    assert np.linalg.norm(rig.true_pos[:2] - held_at[:2]) < 0.3


def test_gcs_heartbeats_resuming_during_the_hold_clear_the_failsafe(rig):
    """Same failsafe parameters; heartbeats stop for 3 s (the hold starts at 2 s) and then come back: a
    "ground station back" STATUSTEXT, the failsafe cleared, HEARTBEAT back to MAV_STATE_ACTIVE, and 10 s
    later the vehicle still flies in HOLD (no landing), within 10 cm of where it held (measured 1.8 cm)."""
    _gcs_failsafe_rig(rig)
    rig.run_until(lambda: rig.just_sent_heartbeat, 1.1, "a heartbeat")
    rig.heartbeats = False
    last = rig.last_heartbeat_t
    rig.run_until(lambda: rig.commander.failsafe is not None, 3.0, "link-loss failsafe")
    rig.run(last + 3.0 - rig.t)
    held_at = rig.true_pos
    rig.heartbeats = True
    rig.run_until(lambda: rig.just_sent_heartbeat, 1.1, "a heartbeat again")
    rig.step()
    assert rig.commander.failsafe is None
    assert any(text == "ground station back" for _, _, text in rig.texts(last))
    rig.run(10.0)
    assert rig.stack.armed and rig.commander.mode.value == "HOLD"
    assert not any("landing" in text for _, _, text in rig.texts(last))
    assert rig.heartbeat().system_status == M.MAV_STATE_ACTIVE
    assert np.linalg.norm(rig.true_pos - held_at) < 0.1


def test_after_a_link_loss_landing_and_the_links_return_the_vehicle_reports_standby(rig):
    """The link-loss failsafe lands and disarms the vehicle; then the GCS heartbeats resume. Disarmed on the
    floor with the link back, HEARTBEAT.system_status must be MAV_STATE_STANDBY. Measured: MAV_STATE_CRITICAL
    5 s after the link's return (Commander._check_failsafes returns early on the ground)."""
    _gcs_failsafe_rig(rig)
    rig.heartbeats = False
    rig.run_until(lambda: not rig.stack.armed, 30, "disarmed after the link-loss landing")
    rig.heartbeats = True
    rig.run(5.0)
    assert not armed_flag(rig.heartbeat())
    assert rig.heartbeat().system_status == M.MAV_STATE_STANDBY


# ----- positioning loss -----

def test_external_positioning_loss_lands_on_dead_reckoning_without_tipping_over(rig):
    """POS_SOURCE = 1: VISION_POSITION_ESTIMATE at 50 Hz from the true state (NED position, NED roll, pitch,
    yaw) is the only positioning; the vehicle takes off and hovers on it within 5 cm of the take-off point.
    The poses stop: after FS_POS_TIMEOUT (0.5 s) a CRITICAL STATUSTEXT about positioning, mode LAND, and the
    vehicle descends on dead reckoning to the floor and disarms, true roll and pitch below 5 deg all the
    way (measured 1.2 deg), drifting less than 1 m horizontally (measured 0.69 m in 6.85 s), GPS_RAW_INT
    reporting no fix."""
    rig.set_param("POS_SOURCE", 1)
    feeding = [True]

    def vision(r: Rig) -> None:
        if feeding[0] and r.vehicle.vehicle.time_ns % 20_000_000 == 0:
            r.send(r.gcs.vision_position_estimate_encode(int(r.t * 1e6), *enu_to_ned(r.true_pos),
                                                          *euler_enu_to_ned(*r.true_rpy)))

    rig.hooks.append(vision)
    take_off(rig)
    home = rig.commander.home.copy()
    rig.run(3.0)
    assert np.linalg.norm(rig.true_pos[:2] - home[:2]) < 0.05
    assert rig.true_pos[2] - home[2] == pytest.approx(1.0, abs=0.1)

    feeding[0] = False
    stopped, start_xy = rig.t, rig.true_pos[:2]
    worst_tilt = 0.0
    while rig.stack.armed and rig.t < stopped + 20:
        rig.step()
        worst_tilt = max(worst_tilt, float(np.max(np.abs(rig.true_rpy[:2]))))
    lost = first(rig.texts(stopped), lambda x: "positioning" in x[2])
    assert lost is not None and lost[1] <= M.MAV_SEVERITY_CRITICAL
    assert 0.5 <= lost[0] - stopped <= 0.6
    assert any(text == "mode LAND" for _, _, text in rig.texts(stopped))
    assert not rig.stack.armed, "still armed 20 s after the poses stopped"
    assert rig.true_pos[2] == pytest.approx(home[2], abs=0.01)
    assert math.degrees(worst_tilt) < 5.0
    assert np.linalg.norm(rig.true_pos[:2] - start_xy) < 1.0
    assert rig.of("GPS_RAW_INT")[-1][1].fix_type == M.GPS_FIX_TYPE_NO_FIX


# ----- battery -----

def _small_battery(rig: Rig, spec: BatterySpec) -> None:
    """Fit the vehicle (before its first step) with a pack of `spec`."""
    rig.vehicle.vehicle.world.fit_battery(spec)


def test_battery_critical_in_flight_lands_with_a_battery_statustext(rig):
    """A 0.15 Ah pack at 20 % charge (14.6 V at rest): arming passes (above BAT_LOW_V = 14.0 V), the
    vehicle takes off and hovers while the pack drains; once the measured voltage falls below BAT_CRIT_V
    (13.6 V) a CRITICAL STATUSTEXT "battery critical (... V): landing", mode LAND, and the vehicle lands
    and disarms. Measured: 9.2 s after NAV_TAKEOFF, at 13.58 V. Re-arming is then refused, "battery low"."""
    _small_battery(rig, BatterySpec(capacity_ah=0.15, initial_charge=0.2))
    take_off(rig)
    home = rig.commander.home.copy()
    assert rig.true_pos[2] - home[2] > 0.9
    start = rig.t
    rig.run_until(lambda: rig.commander.mode.value == "LAND", 20, "battery failsafe")
    text = first(rig.texts(start), lambda x: "battery" in x[2])
    assert text is not None and text[1] <= M.MAV_SEVERITY_CRITICAL and "landing" in text[2]
    volts = float(text[2].split("(")[1].split(" V")[0])
    assert 13.0 < volts <= 13.6  # the failsafe acts on a 1 s low-pass of the voltage: it reads the threshold
    assert rig.true_pos[2] - home[2] > 0.9  # it was flying
    rig.run_until(lambda: not rig.stack.armed, 15, "disarmed")
    assert rig.true_pos[2] == pytest.approx(home[2], abs=0.01)
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_DENIED]
    assert any("battery low" in t for _, _, t in rig.texts(rig.t - 0.01))


# ----- offboard -----

def _offboard_stream(north: float, east: float, down: float, yaw_ned: float):
    """A hook streaming one position setpoint at 20 Hz; its `last` holds the time of the latest one sent."""
    def hook(r: Rig) -> None:
        if r.vehicle.vehicle.time_ns % 50_000_000 == 0:  # 20 Hz
            hook.last = r.t
            r.send(r.gcs.set_position_target_local_ned_encode(int(r.t * 1000), 1, 1, M.MAV_FRAME_LOCAL_NED,
                                                              POSITION_ONLY, north, east, down, 0, 0, 0, 0, 0, 0,
                                                              yaw_ned, 0))
    return hook


def test_offboard_position_setpoints_fly_to_the_point_and_their_end_returns_to_hold(rig):
    """Hovering, SET_POSITION_TARGET_LOCAL_NED at 20 Hz (position and yaw; velocity, acceleration and yaw
    rate ignored) for north 0.5, east 1.0, down -1.2 (LOCAL_NED's origin is K_E's) facing east change no mode
    by themselves (as on PX4); DO_SET_MODE OFFBOARD while they stream makes the mode OFFBOARD (HEARTBEAT
    main mode 6) and the true position comes within 5 cm of K_E (1.0, 0.5, 1.2)
    (measured 2.5 s after the first setpoint; 3.0 cm 5 s later). The stream stops: 0.5 s (OFB_TIMEOUT,
    within 2 control periods) after the last setpoint the mode is HOLD again, and 3 s later the vehicle is
    still within 5 cm of the setpoint (measured 1.8 cm)."""
    take_off(rig)
    stream = _offboard_stream(0.5, 1.0, -1.2, math.pi / 2)
    rig.hooks.append(stream)
    rig.run(0.5)
    assert rig.commander.mode.value == "HOLD"
    reply = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAIN_OFFBOARD, 0)
    assert [m.result for m in reply if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    target = np.array([1.0, 0.5, 1.2])
    rig.run_until(lambda: np.linalg.norm(rig.true_pos - target) < 0.05, 15, "offboard setpoint reached")
    rig.run(5.0)
    assert np.linalg.norm(rig.true_pos - target) < 0.05
    assert rig.commander.mode.value == "OFFBOARD"
    assert px4_mode(rig.heartbeat())[0] == MAIN_OFFBOARD

    rig.hooks.remove(stream)
    stopped = stream.last
    rig.run_until(lambda: rig.commander.mode.value == "HOLD", 2.0, "HOLD after the stream")
    assert 0.5 <= rig.t - stopped <= 0.52
    assert any("offboard setpoints stopped" in text for _, _, text in rig.texts(stopped))
    rig.run(3.0)
    assert np.linalg.norm(rig.true_pos - target) < 0.05
    assert px4_mode(rig.heartbeat()) == (MAIN_AUTO, SUB_LOITER)


def test_battery_failsafe_landing_is_not_cancelled_by_a_running_offboard_stream(rig):
    """Flying OFFBOARD with the setpoint stream still running, the battery turns critical (charge set to
    5 %): the failsafe LAND sticks, so the vehicle lands and disarms within 15 s, with few STATUSTEXTs.
    (Before setpoints stopped switching modes by themselves, the mode flipped LAND -> OFFBOARD every
    setpoint: 902 STATUSTEXTs in 15 s, still hovering.)"""
    take_off(rig)
    rig.hooks.append(_offboard_stream(0.0, 0.0, -1.1, math.pi / 2))
    rig.run(0.5)
    rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAIN_OFFBOARD, 0)
    rig.run(3.0)
    assert rig.commander.mode.value == "OFFBOARD"
    b = rig.world.battery
    rig.world.battery = b._replace(charge=0.05)
    start = rig.t
    rig.run_until(lambda: rig.commander.mode.value == "LAND", 2.0, "battery failsafe")
    rig.run(15.0)
    assert not rig.stack.armed
    assert rig.true_pos[2] < 0.1
    assert len(rig.texts(start)) < 20


# ----- DO_SET_MODE -----

def test_do_set_mode_loiter_accepted_posctl_unsupported_offboard_without_setpoints_denied(rig):
    """During the take-off climb DO_SET_MODE (CUSTOM_MODE_ENABLED, main 4 AUTO, sub 3 LOITER) is ACCEPTED:
    mode HOLD, AUTO.LOITER in HEARTBEAT, and the climb stops below MIS_TAKEOFF_ALT (1 m; measured stopped
    at 0.63 m). POSCTL (main 3) is answered UNSUPPORTED with a STATUSTEXT and changes nothing; OFFBOARD
    (main 6) before any setpoint is DENIED and changes nothing."""
    rig.run(3.0)
    rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    home = rig.commander.home.copy()
    rig.run(1.5)
    assert rig.commander.mode.value == "TAKEOFF"
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    reply = rig.command(M.MAV_CMD_DO_SET_MODE, flag, MAIN_AUTO, SUB_LOITER)
    assert rig.acks(reply, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_ACCEPTED]
    assert rig.commander.mode.value == "HOLD"
    rig.run(4.0)
    assert px4_mode(rig.heartbeat()) == (MAIN_AUTO, SUB_LOITER)
    assert 0.2 < rig.true_pos[2] - home[2] < 0.9

    since = rig.t
    reply = rig.command(M.MAV_CMD_DO_SET_MODE, flag, MAIN_POSCTL, 0)
    assert rig.acks(reply, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_UNSUPPORTED]
    assert any("unsupported" in text for _, _, text in rig.texts(since))
    reply = rig.command(M.MAV_CMD_DO_SET_MODE, flag, MAIN_OFFBOARD, 0)
    assert rig.acks(reply, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_DENIED]
    rig.run(1.1)
    assert rig.commander.mode.value == "HOLD" and px4_mode(rig.heartbeat()) == (MAIN_AUTO, SUB_LOITER)

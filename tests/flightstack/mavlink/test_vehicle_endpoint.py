"""The vehicle's MAVLink endpoint (flightstack/mavlink/endpoint.py) inside a whole `SitlVehicle`, in process:
a ground station written here packs MAVLink 2 into `endpoint.receive` and parses `endpoint.outbox` after
every control period. Telemetry rates, frame conversions, identity messages, small services, external
poses and a mission's speed change, all on simulated time (100 steps = 1 s).
"""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import STEPS_PER_S, Rig, upload_mission

from flightstack.mavlink.ftp import FTP_NAK
from flightstack.mavlink.telemetry.streams import DEFAULT_RATES_HZ
from frames.ned import GeoOrigin, enu_to_ned, quat_enu_to_ned
from frames.rotations import quat_from_euler

NAN = math.nan
ORIGIN = GeoOrigin()
LOCAL = M.MAV_FRAME_LOCAL_NED


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def of(messages, kind: str) -> list:
    return [m for m in messages if m.get_type() == kind]


def acks(messages, command: int) -> list[int]:
    return [m.result for m in of(messages, "COMMAND_ACK") if m.command == command]


def take_off(rig: Rig) -> None:
    """3 s on the ground, NAV_TAKEOFF (MIS_TAKEOFF_ALT, 1 m), wait for HOLD, then 5 s of hover."""
    rig.run(3.0)
    assert acks(rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN), M.MAV_CMD_NAV_TAKEOFF) == [
        M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: rig.commander.mode.value == "HOLD", 15, "take-off done")
    rig.run(5.0)


# ----- telemetry streams -----

def test_default_telemetry_rates_over_10_simulated_seconds(rig):
    """Every stream of DEFAULT_RATES_HZ, counted over 10 s (after 1 s of start-up), is its rate * 10 s
    within one message: HEARTBEAT 10, ATTITUDE 200, GLOBAL_POSITION_INT 100, ... (measured: all exact).
    The brief's bound is +-1 message per second; this one is ten times tighter. POSITION_TARGET_LOCAL_NED,
    ATTITUDE_TARGET and THR_MEAS are silent on the floor (no flight is commanded, so there is no setpoint)
    and checked in flight instead."""
    rig.run(1.0)
    messages = rig.run(10.0)
    counts = {mid: sum(1 for m in messages if m.get_msgId() == mid) for mid in DEFAULT_RATES_HZ}
    in_flight_only = {M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_ATTITUDE_TARGET,
                      M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT}
    assert all(counts[mid] == 0 for mid in in_flight_only)
    for mid, hz in DEFAULT_RATES_HZ.items():
        if mid in in_flight_only:
            continue
        assert abs(counts[mid] - 10 * hz) <= 1, (M.mavlink_map[mid].msgname, counts[mid], hz)
    assert counts[M.MAVLINK_MSG_ID_HEARTBEAT] == 10
    assert counts[M.MAVLINK_MSG_ID_ATTITUDE] == 200
    assert counts[M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] == 100
    beats = of(messages, "HEARTBEAT")
    assert all(b.type == M.MAV_TYPE_QUADROTOR and b.autopilot == M.MAV_AUTOPILOT_PX4 for b in beats)


def test_set_message_interval_100_hz_then_off_then_request_data_stream_5_hz(rig):
    """SET_MESSAGE_INTERVAL(ATTITUDE, 10000 us) is ACCEPTED and, 0.1 s later, gives one ATTITUDE every
    control period: 100 in 1 s, no gap of time_boot_ms above 10 ms. Interval -1: no ATTITUDE at all for
    2 s (ATTITUDE_QUATERNION keeps its 20 Hz). REQUEST_DATA_STREAM(EXTRA1, 5 Hz, start): ATTITUDE and
    ATTITUDE_QUATERNION at 5 Hz, 50 +- 1 in 10 s, 200 ms apart from the third on (measured: ATTITUDE 51,
    ATTITUDE_QUATERNION 50)."""
    rig.run(1.0)
    reply = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 10_000)
    assert acks(reply, M.MAV_CMD_SET_MESSAGE_INTERVAL) == [M.MAV_RESULT_ACCEPTED]
    rig.run(0.1)
    times = [m.time_boot_ms for m in of(rig.run(1.0), "ATTITUDE")]
    assert len(times) == 100
    assert max(np.diff(times)) == 10

    reply = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert acks(reply, M.MAV_CMD_SET_MESSAGE_INTERVAL) == [M.MAV_RESULT_ACCEPTED]
    quiet = rig.run(2.0)
    assert of(quiet, "ATTITUDE") == []
    assert len(of(quiet, "ATTITUDE_QUATERNION")) == 40

    rig.send(rig.gcs.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 5, 1))
    messages = rig.run(10.0)
    for kind in ("ATTITUDE", "ATTITUDE_QUATERNION"):
        times = [m.time_boot_ms for m in of(messages, kind)]
        assert abs(len(times) - 50) <= 1, (kind, len(times))
        assert set(np.diff(times)[2:]) == {200}, kind


def test_a_restarted_stream_keeps_its_interval_from_the_first_message(rig):
    """ATTITUDE stopped (SET_MESSAGE_INTERVAL -1) for 2 s and restarted at 5 Hz (SET_MESSAGE_INTERVAL
    200000 us): consecutive ATTITUDEs must be 200 ms apart from the first. Measured: the first two are
    10 ms apart (tick: `_next_ns = max(next + interval, now)` with a `next` from before the stop)."""
    rig.run(1.0)
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    rig.run(2.0)
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 200_000)
    times = [m.time_boot_ms for m in of(rig.run(3.0), "ATTITUDE")]
    assert min(np.diff(times)) >= 200, times[:4]


# ----- frames -----

def test_position_attitude_and_global_position_are_the_ned_conversions_of_the_estimate(tmp_path):
    """Hovering 1 m up at K_E (1.0, -0.5) facing K_E +x (east), for 2 s, every LOCAL_POSITION_NED equals
    (est y, est x, -est z) of that period's estimate (float32, 1e-5 m) and is within 3 cm of the truth;
    ATTITUDE is (roll, -pitch, pi/2 - yaw) of the estimate, so yaw reads +pi/2 (within 1 deg; measured
    90.2 deg); GLOBAL_POSITION_INT lat/lon are GeoOrigin().to_global(estimate) within one 1e-7 deg unit,
    alt is 105 m + est z in mm, relative_alt is est z - home z in mm (measured 991 mm). Turned to face
    north (DO_REPOSITION yaw 0 deg; the yaw prefilter, REF_TF_YAW = 5 s, takes ~45 s) ATTITUDE.yaw reads 0
    and GLOBAL_POSITION_INT.hdg 0 (within 1 deg)."""
    rig = Rig(tmp_path, spawn_xy=(1.0, -0.5))
    try:
        take_off(rig)
        home = rig.commander.home
        checked = 0
        for _ in range(2 * STEPS_PER_S):
            messages = rig.step()
            est = rig.stack.estimate
            for m in of(messages, "LOCAL_POSITION_NED"):
                assert [m.x, m.y, m.z] == pytest.approx([est.position[1], est.position[0], -est.position[2]],
                                                        abs=1e-5)
                assert [m.vx, m.vy, m.vz] == pytest.approx(list(enu_to_ned(est.velocity)), abs=1e-5)
                assert np.linalg.norm(np.array([m.y, m.x, -m.z]) - rig.true_pos) < 0.03
                checked += 1
            for m in of(messages, "ATTITUDE"):
                roll, pitch, yaw = est.attitude
                assert m.roll == pytest.approx(roll, abs=1e-6) and m.pitch == pytest.approx(-pitch, abs=1e-6)
                assert m.yaw == pytest.approx((math.pi / 2 - yaw + math.pi) % (2 * math.pi) - math.pi, abs=1e-5)
                assert m.yaw == pytest.approx(math.pi / 2, abs=math.radians(1.0))
                checked += 1
            for m in of(messages, "GLOBAL_POSITION_INT"):
                lat, lon, alt = ORIGIN.to_global(est.position)
                assert abs(m.lat - lat * 1e7) <= 1 and abs(m.lon - lon * 1e7) <= 1
                assert abs(m.alt - alt * 1000) <= 1
                assert abs(m.relative_alt - (est.position[2] - home[2]) * 1000) <= 1
                assert m.relative_alt == pytest.approx(1000, abs=50)
                checked += 1
        assert checked == 2 * (10 + 20 + 10)  # 2 s of LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT

        lat, lon, _ = ORIGIN.to_global(rig.stack.prefilter.state[0, :3])
        rig.send(rig.gcs.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                            -1, 0, 0, 0.0, round(lat * 1e7), round(lon * 1e7), NAN))
        rig.run_until(lambda: abs(rig.true_rpy[2] - math.pi / 2) < math.radians(0.5), 90, "facing north")
        messages = rig.run(1.0)
        assert rig.stack.estimate.attitude[2] == pytest.approx(math.pi / 2, abs=math.radians(1.0))
        assert of(messages, "ATTITUDE")[-1].yaw == pytest.approx(0.0, abs=math.radians(1.0))
        hdg = of(messages, "GLOBAL_POSITION_INT")[-1].hdg
        assert min(hdg, 36000 - hdg) <= 100
    finally:
        rig.close()


def test_highres_imu_reads_the_frd_specific_force_at_rest(rig):
    """On the floor, HIGHRES_IMU (raised to 100 Hz) averaged over 3 s reads the body FRD specific force:
    z = -9.81 m/s^2 within 0.1 (measured -9.783: the sensor's 0.03 m/s^2 bias), x and y within 0.15 of 0
    (measured 0.06, -0.01; noise 0.33 m/s^2 per sample): the 45 deg turned, tilted IMU board is rotated
    back into the body frame (left in sensor axes, roll 0.03 / pitch -0.02 would leave up to 0.3 m/s^2)."""
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 10_000)
    rig.run(2.0)
    samples = np.array([[m.xacc, m.yacc, m.zacc] for m in of(rig.run(3.0), "HIGHRES_IMU")])
    assert len(samples) == 300
    mean = samples.mean(axis=0)
    assert mean[2] == pytest.approx(-9.81, abs=0.1)
    assert abs(mean[0]) < 0.15 and abs(mean[1]) < 0.15


# ----- identity and status -----

def test_home_position_and_gps_global_origin_agree_with_geo_origin(rig):
    """After arming, HOME_POSITION's lat/lon/alt are GeoOrigin().to_global(home) and x, y, z the NED home
    (within one 1e-7 deg unit, 1 mm); GPS_GLOBAL_ORIGIN is GeoOrigin (47.4725 N, 19.0596 E, 105 m) within
    one unit. Both are streamed by default."""
    rig.run(3.0)
    assert acks(rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), M.MAV_CMD_COMPONENT_ARM_DISARM) == [
        M.MAV_RESULT_ACCEPTED]
    messages = rig.run(5.0)
    home = rig.commander.home
    lat, lon, alt = ORIGIN.to_global(home)
    homes, origins = of(messages, "HOME_POSITION"), of(messages, "GPS_GLOBAL_ORIGIN")
    assert len(homes) >= 2 and len(origins) >= 1
    for h in homes:
        assert abs(h.latitude - lat * 1e7) <= 1 and abs(h.longitude - lon * 1e7) <= 1
        assert abs(h.altitude - alt * 1000) <= 1
        assert [h.x, h.y, h.z] == pytest.approx(list(enu_to_ned(home)), abs=1e-5)
    for o in origins:
        assert abs(o.latitude - ORIGIN.lat_deg * 1e7) <= 1 and abs(o.longitude - ORIGIN.lon_deg * 1e7) <= 1
        assert o.altitude == round(ORIGIN.alt_m * 1000)


def test_gps_global_origin_is_geo_origin_to_the_unit(rig):
    """GPS_GLOBAL_ORIGIN must carry round(47.4725e7) = 474725000. Measured 474724999: int(47.4725 * 1e7) is
    int(474724999.99999994). The same int() truncation biases every lat/lon/alt the endpoint sends
    (GLOBAL_POSITION_INT, HOME_POSITION, GPS_RAW_INT) by up to one unit towards zero (1.1 cm north)."""
    messages = rig.run(5.5)
    origin = of(messages, "GPS_GLOBAL_ORIGIN")[-1]
    assert origin.latitude == round(ORIGIN.lat_deg * 1e7)
    assert origin.longitude == round(ORIGIN.lon_deg * 1e7)


def test_sys_status_sensor_bits_and_battery_voltage(rig):
    """SYS_STATUS present and enabled always list GPS and PREARM_CHECK; before the first power and pose
    samples (the first period) health lacks GPS and PREARM_CHECK and voltage is 65535 (unknown); once ready
    (after 3 s) health has GPS, AHRS, PREARM_CHECK and BATTERY, and every SYS_STATUS voltage is
    int(stack.battery_voltage * 1000) mV of that period (measured 16813 mV)."""
    first = of(rig.step(), "SYS_STATUS")[0]
    for bits in (first.onboard_control_sensors_present, first.onboard_control_sensors_enabled):
        assert bits & M.MAV_SYS_STATUS_SENSOR_GPS and bits & M.MAV_SYS_STATUS_PREARM_CHECK
    assert not first.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert not first.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert first.voltage_battery == 65535

    rig.run(3.0)
    seen = 0
    for _ in range(2 * STEPS_PER_S):
        for m in of(rig.step(), "SYS_STATUS"):
            h = m.onboard_control_sensors_health
            for bit in (M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_AHRS, M.MAV_SYS_STATUS_PREARM_CHECK,
                        M.MAV_SYS_STATUS_SENSOR_BATTERY):
                assert h & bit, hex(h)
            assert m.voltage_battery == int(rig.stack.battery_voltage * 1000)
            assert 16000 < m.voltage_battery < 17000
            seen += 1
    assert seen == 4


def test_vfr_hud_altitude_is_msl(rig):
    """VFR_HUD.alt is "Current altitude (MSL)" (common.xml): on the floor it must agree with
    GLOBAL_POSITION_INT.alt (105.08 m here) within 5 cm. Measured: 0.079 m (est z above the floor)."""
    messages = rig.run(3.0)
    hud, position = of(messages, "VFR_HUD")[-1], of(messages, "GLOBAL_POSITION_INT")[-1]
    assert hud.alt == pytest.approx(position.alt / 1000, abs=0.05)


# ----- STATUSTEXT -----

def test_long_statustext_is_chunked_with_one_id_and_increasing_chunk_seq(rig):
    """ARM before any positioning is answered with "arming denied: estimator not running: no positioning
    received" (62 characters): two STATUSTEXTs with the same nonzero id, chunk_seq 0 then 1, the first
    exactly 50 characters, together the whole text. A short one ("mode ...", "armed") has id 0."""
    texts = of(rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), "STATUSTEXT")
    assert len(texts) == 2
    assert texts[0].id == texts[1].id != 0
    assert [t.chunk_seq for t in texts] == [0, 1]
    assert len(texts[0].text) == 50 and len(texts[1].text) < 50
    assert texts[0].text + texts[1].text == "arming denied: estimator not running: no positioning received"
    assert all(t.severity == M.MAV_SEVERITY_WARNING for t in texts)

    rig.run(3.0)
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    short = of(rig.step(), "STATUSTEXT")
    assert [t.text for t in short] == ["armed"] and short[0].id == 0


def test_two_long_statustexts_in_one_period_get_different_ids(rig):
    """Two texts longer than 50 characters sent within one control period get different chunk ids, so a
    receiver reassembling by id cannot mix them. (The id once came from the tick's time: two texts of one
    period shared it.)"""
    rig.vehicle.endpoint.statustext(4, "first long text " + "a" * 60)
    rig.vehicle.endpoint.statustext(4, "second long text " + "b" * 60)
    texts = [m for m in rig.step() if m.get_type() == "STATUSTEXT"]  # queued on the link, sent in its period
    ids = {m.id for m in texts}
    assert len(texts) == 4 and len(ids) == 2 and 0 not in ids


# ----- small services -----

def test_request_message_get_home_position_ping_and_ftp(rig):
    """REQUEST_MESSAGE of an id the vehicle has no builder for (WIND_COV, and 12345) -> UNSUPPORTED;
    REQUEST_MESSAGE(AUTOPILOT_VERSION) -> ACCEPTED and the message (MAVLink 2, MISSION_INT capabilities);
    MAV_CMD_GET_HOME_POSITION -> ACCEPTED and a HOME_POSITION; PING (target 0/0) -> PING with the same
    seq and time_usec addressed to us; FILE_TRANSFER_PROTOCOL (OpenFileRO) -> a NAK (payload[3] == 129)
    echoing seq and opcode with error UnknownCommand (9), addressed to us."""
    rig.run(3.0)
    for unknown in (M.MAVLINK_MSG_ID_WIND_COV, 12345):
        assert acks(rig.command(M.MAV_CMD_REQUEST_MESSAGE, unknown), M.MAV_CMD_REQUEST_MESSAGE) == [
            M.MAV_RESULT_UNSUPPORTED]
    reply = rig.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert acks(reply, M.MAV_CMD_REQUEST_MESSAGE) == [M.MAV_RESULT_ACCEPTED]
    version = of(reply, "AUTOPILOT_VERSION")
    assert len(version) == 1 and version[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT

    reply = rig.command(M.MAV_CMD_GET_HOME_POSITION)
    assert acks(reply, M.MAV_CMD_GET_HOME_POSITION) == [M.MAV_RESULT_ACCEPTED]
    assert len(of(reply, "HOME_POSITION")) == 1

    pong = of(rig.send(rig.gcs.ping_encode(123_456_789, 4242, 0, 0)), "PING")
    assert len(pong) == 1 and pong[0].seq == 4242 and pong[0].time_usec == 123_456_789
    assert (pong[0].target_system, pong[0].target_component) == (255, 190)
    assert of(rig.send(rig.gcs.ping_encode(1, 7, 255, 190)), "PING") == []  # a response is not answered

    request = bytearray(251)
    request[0:2] = (17).to_bytes(2, "little")
    request[3] = 4  # OpenFileRO
    request[4] = 12
    request[12:24] = b"@PARAM/param"
    nak = of(rig.send(rig.gcs.file_transfer_protocol_encode(0, 1, 1, request)), "FILE_TRANSFER_PROTOCOL")
    assert len(nak) == 1
    payload = bytes(nak[0].payload)
    assert payload[3] == FTP_NAK == 129
    assert int.from_bytes(payload[0:2], "little") == 17 and payload[5] == 4 and payload[12] == 9
    assert (nak[0].target_system, nak[0].target_component) == (255, 190)


def test_timesync_request_is_answered(rig):
    """TIMESYNC with tc1 = 0 and ts1 = 123456789 must be answered by a TIMESYNC with tc1 != 0 (the
    vehicle's time, ns) and ts1 echoed. Measured: `receive` raises TypeError ("takes 3 positional
    arguments but 5 were given"); in `quadstack sitl` that exception ends the whole simulation loop."""
    rig.run(1.0)
    reply = of(rig.send(rig.gcs.timesync_encode(0, 123_456_789)), "TIMESYNC")
    assert len(reply) == 1 and reply[0].tc1 != 0 and reply[0].ts1 == 123_456_789


# ----- external poses -----

def test_att_pos_mocap_with_a_north_offset_is_fused(rig):
    """POS_SOURCE = 1 and ATT_POS_MOCAP at 50 Hz from the true pose (q as FRD in NED) with +0.3 m added to
    x (north): the estimate's K_E y converges to true y + 0.3 within 2 cm (measured: within 1.5 mm over
    3-5 s) while x and z follow the truth within 2 cm (2.7 mm); LOCAL_POSITION_NED.x reports the shifted
    north."""
    rig.set_param("POS_SOURCE", 1)

    def mocap(r: Rig) -> None:
        if r.vehicle.vehicle.time_ns % 20_000_000 == 0:
            ned = enu_to_ned(r.true_pos) + np.array([0.3, 0.0, 0.0])
            q = quat_enu_to_ned(quat_from_euler(*r.true_rpy))
            r.send(r.gcs.att_pos_mocap_encode(int(r.t * 1e6), list(q), *ned))

    rig.hooks.append(mocap)
    rig.run(3.0)
    errors = []
    for _ in range(2 * STEPS_PER_S):
        rig.step()
        errors.append(rig.stack.estimate.position - rig.true_pos - np.array([0.0, 0.3, 0.0]))
    assert np.max(np.abs(errors)) < 0.02
    assert rig.vehicle.endpoint.external_pose is not None
    assert rig.vehicle.endpoint.external_pose.variance is None  # the covariance was left at zeros: unknown
    assert np.degrees(abs(rig.stack.estimate.attitude[2] - rig.true_rpy[2])) < 1.0
    local = [m for t, m in rig.log if m.get_type() == "LOCAL_POSITION_NED" and t > rig.t - 1.0]
    assert local[-1].x == pytest.approx(rig.true_pos[1] + 0.3, abs=0.02)


# ----- missions -----

def test_mission_do_change_speed_sets_the_speed_of_the_following_leg(rig):
    """NAV_WP_SPACING = 0.15 m (a default cruise of 0.13 m/s), then a mission: take-off 1 m, waypoint 1.5 m
    west, DO_CHANGE_SPEED 0.4 m/s, waypoint 1.5 m east (a 3 m leg), land; yaw 90 deg (east) throughout.
    Over the middle 1.5 m of the 3 m leg the true speed is 0.4 m/s within 25 % (measured 0.36 m/s, 1.5 cm
    off the line), while the first leg, before the item, flew at the default (below 0.2 m/s; measured
    0.11 m/s): with the default spacing, 0.34 m/s, the 25 % bound alone could not tell. The mission ends
    with a landing at its last point."""
    rig.set_param("NAV_WP_SPACING", 0.15)
    rig.run(3.0)
    z = -1.08  # NED, the take-off height (home 0.08 m + 1 m)
    items = [
        (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 1.0),
        (LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 90.0, 0, -15_000, z),
        (LOCAL, M.MAV_CMD_DO_CHANGE_SPEED, 1, 0.4, -1, 0, 0, 0, 0),
        (LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 90.0, 0, 15_000, z),
        (LOCAL, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, 0, 15_000, 0),
    ]
    assert upload_mission(rig, items) == M.MAV_MISSION_ACCEPTED
    assert acks(rig.command(M.MAV_CMD_MISSION_START, 0, 0), M.MAV_CMD_MISSION_START) == [M.MAV_RESULT_ACCEPTED]
    track = []
    while rig.stack.armed and rig.t < 90:
        rig.step()
        track.append((rig.t, *rig.true_pos))
    track = np.array(track)
    assert not rig.stack.armed, "mission not finished in 90 s"

    def crossing(x: float, eastward: bool) -> float:
        """First time the true x passes x in that direction (interpolated)."""
        t, xs = track[:, 0], track[:, 1]
        hits = np.nonzero((xs[:-1] < x) & (xs[1:] >= x) if eastward else (xs[:-1] > x) & (xs[1:] <= x))[0]
        k = hits[0]
        return float(t[k] + (x - xs[k]) / (xs[k + 1] - xs[k]) * (t[k + 1] - t[k]))

    leg_speed = 1.5 / (crossing(0.75, True) - crossing(-0.75, True))
    first_leg_speed = 0.5 / (crossing(-1.0, False) - crossing(-0.5, False))
    assert leg_speed == pytest.approx(0.4, rel=0.25)
    assert first_leg_speed < 0.2
    assert np.abs(track[(track[:, 1] > -0.75) & (track[:, 1] < 0.75), 2]).max() < 0.1  # on the line y = 0
    assert np.linalg.norm(rig.true_pos[:2] - [1.5, 0.0]) < 0.1


def test_clearing_the_mission_in_flight_does_not_crash_the_endpoint(rig):
    """Mission take-off 1 m / waypoint / waypoint / land started; MISSION_CLEAR_ALL (ACCEPTED) during the
    climb. The vehicle holds (mode HOLD) and keeps flying, the endpoint ticking, for 20 s. (Once, when the take-off
    item completed, tick raised ValueError("no mission item 0 (mission of 0)"), which in
    `quadstack sitl` ended the simulation loop with the vehicle in the air.)"""
    rig.run(3.0)
    items = [
        (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 1.0),
        (LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 90.0, 0, 10_000, -1.08),
        (LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 90.0, 10_000, 10_000, -1.08),
        (LOCAL, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, 10_000, 10_000, 0),
    ]
    assert upload_mission(rig, items) == M.MAV_MISSION_ACCEPTED
    rig.command(M.MAV_CMD_MISSION_START, 0, 0)
    rig.run_until(lambda: rig.true_pos[2] > 0.9, 10, "climbing")
    cleared = of(rig.send(rig.gcs.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_MISSION)), "MISSION_ACK")
    assert [a.type for a in cleared] == [M.MAV_MISSION_ACCEPTED]
    rig.run(20.0)
    assert rig.stack.armed and rig.true_pos[2] > 0.5 and rig.commander.mode.value == "HOLD"

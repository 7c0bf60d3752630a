"""End to end with MAVSDK (mavsdk_server, the C++ MAVSDK, through its Python gRPC wrapper) as the
client, against `quadstack sitl` in its own process: nobody here wrote the judge."""

import asyncio
import math

import mavsdk_grpc as mavsdk
import pytest
from mavsdk_grpc.mission import MissionItem, MissionPlan
from mavsdk_grpc.param import ParamError
from sitl_helpers import free_tcp_port, free_udp_port

from frames.ned import GeoOrigin

SPEED = 4.0  # times real time: MAVSDK's own timeouts run on the wall clock and stay comfortable
#: Wall seconds for the whole scenario: 42-111 s measured at load average 9-17 on 2 cores, where the sitl ran at
#: less than its 4x (its MAVSDK waits are on the vehicle's clock or end on a condition).
SCENARIO_S = 900
ACCEPTANCE_M = 0.08  # each waypoint's acceptance radius (NAV_WAYPOINT param2)
WAYPOINTS_ENU = [(1.0, 1.0, 1.5), (1.0, -1.0, 1.5), (-1.0, -1.0, 1.5), (-1.0, 1.0, 1.5)]  # m, K_E (y north)


async def _first(aiter, predicate, timeout: float):
    async def scan():
        async for value in aiter:
            if predicate(value):
                return value
    return await asyncio.wait_for(scan(), timeout)


async def _vehicle_seconds(drone, seconds: float, timeout: float) -> None:
    """Returns once `seconds` of the vehicle's own clock have passed (ATTITUDE_QUATERNION's time_boot_ms, which
    MAVSDK hands over as timestamp_us), however fast the sitl manages to run."""
    start = await _first(drone.telemetry.attitude_quaternion(), lambda q: True, timeout)
    await _first(drone.telemetry.attitude_quaternion(),
                 lambda q: q.timestamp_us >= start.timestamp_us + seconds * 1e6, timeout)


async def _scenario(gcs_port: int, grpc_port: int) -> dict:
    drone = mavsdk.System(port=grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{gcs_port}")
    await _first(drone.core.connection_state(), lambda s: s.is_connected, 120)
    out = {}

    every = await asyncio.wait_for(drone.param.get_all_params(), 120)
    out["param_names"] = {p.name for p in every.float_params} | {p.name for p in every.int_params}
    await drone.param.set_param_float("BS_POS_A1", 0.75)
    out["read_back"] = await drone.param.get_param_float("BS_POS_A1")
    try:
        await drone.param.set_param_float("BS_POS_A1", 1000.0)
        out["refused"] = False
    except ParamError as err:
        out["refused"] = True
        out["refusal"] = str(err._result.result)
    out["after_refusal"] = await drone.param.get_param_float("BS_POS_A1")
    await drone.param.set_param_int("BS_FULL_MODEL", 1)  # an INT32, bytewise encoded
    out["int_param"] = await drone.param.get_param_int("BS_FULL_MODEL")

    await _first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok
                 and h.is_armable, 120)
    out["health_all_ok"] = await _first(drone.telemetry.health_all_ok(), lambda ok: ok, 60)
    await drone.action.set_takeoff_altitude(1.5)
    await drone.action.arm()
    await drone.action.takeoff()
    pos = await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 1.45, 120)
    out["takeoff_alt"] = pos.relative_altitude_m
    await _vehicle_seconds(drone, 8.0, 120)  # settle over the take-off point

    origin = GeoOrigin()
    items = []
    for x, y, z in WAYPOINTS_ENU:
        lat, lon, _ = origin.to_global((x, y, 0.0))
        items.append(MissionItem(lat, lon, z, 0.5, False, float("nan"), float("nan"), MissionItem.CameraAction.NONE,
                                 float("nan"), float("nan"), ACCEPTANCE_M, 0.0, float("nan"), MissionItem.VehicleAction.NONE))
    await drone.mission.upload_mission(MissionPlan(items))
    downloaded = await drone.mission.download_mission()
    out["downloaded"] = [(round(i.latitude_deg, 7), round(i.longitude_deg, 7)) for i in downloaded.mission_items]
    out["uploaded"] = [(round(i.latitude_deg, 7), round(i.longitude_deg, 7)) for i in items]

    track = []

    async def record():
        async for p in drone.telemetry.position():
            track.append(origin.to_local(p.latitude_deg, p.longitude_deg, origin.alt_m)[:2].tolist() + [p.relative_altitude_m])

    recorder = asyncio.ensure_future(record())
    await drone.mission.start_mission()
    await _first(drone.mission.mission_progress(), lambda m: m.current == m.total == 4, 480)
    out["finished"] = await drone.mission.is_mission_finished()
    await _vehicle_seconds(drone, 4.0, 120)  # holding at the last waypoint
    recorder.cancel()
    out["track"] = track

    await drone.action.land()
    await _first(drone.telemetry.landed_state(), lambda s: s == mavsdk.telemetry.LandedState.ON_GROUND, 240)
    out["armed_after"] = await _first(drone.telemetry.armed(), lambda a: not a, 60) is False
    return out


def test_mavsdk_flies_params_takeoff_mission_land(start_sitl):
    gcs_port = free_udp_port()
    sitl = start_sitl(speed=SPEED, gcs_ports=[gcs_port])
    out = asyncio.run(asyncio.wait_for(_scenario(gcs_port, free_tcp_port()), SCENARIO_S))

    assert {"BS_POS_A1", "MIS_TAKEOFF_ALT", "EKF2_POS_MSD"} <= out["param_names"] and len(out["param_names"]) > 60
    assert out["read_back"] == pytest.approx(0.75)
    assert out["refused"] and out["after_refusal"] == pytest.approx(0.75)
    assert out["int_param"] == 1
    assert out["health_all_ok"]  # magnetometer (the positioning's heading) and geofence healthy too
    assert out["takeoff_alt"] == pytest.approx(1.5, abs=0.1)
    assert out["downloaded"] == out["uploaded"]
    assert out["finished"]
    # the flown path passes within 10 cm of every waypoint (acceptance radius 8 cm), at 1.5 m
    for wx, wy, wz in WAYPOINTS_ENU:
        closest = min(math.dist((wx, wy, wz), p) for p in out["track"])
        assert closest < 0.10, (wx, wy, closest)
    assert out["armed_after"]
    code, log = sitl.stop()
    assert code == 0 and "parameters saved" in log
    assert '"BS_POS_A1": 0.75' in (sitl.data_dir / "params" / "vehicle-1.json").read_text()

"""The ground station in a real headless browser (Debian's chromium, driven by Playwright) against a live
SITL: the page loads, the vehicle appears, the parameter panel lists every parameter, an edit in the page
changes the parameter on the vehicle (read back over MAVLink by the test), and arm + take-off from the
page make the vehicle climb, and the pentagon preset uploaded from the page is the vehicle's mission.
Screenshots are kept in test-artifacts/."""

import os
import shutil
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from sitl_helpers import free_tcp_port, free_udp_port, start_process, wait_until

from flightstack.params import ParamRegistry

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
PAGE_TIMEOUT_MS = 60_000  # Playwright's waits (default 30 s): a loaded machine renders the page slowly
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]

if not Path(CHROMIUM).exists():
    if os.environ.get("CI"):
        raise RuntimeError("chromium is missing: .ci/run installs it")
    pytest.skip("chromium not installed (apt-get install chromium)", allow_module_level=True)


@pytest.fixture
def system(start_sitl, tmp_path):
    mavlink_port, web_port = free_udp_port(), free_tcp_port()
    sitl = start_sitl(speed=2.0, gcs_ports=[mavlink_port])
    telemetry = tmp_path / "telemetry.mcap"
    gcs, output = start_process([sys.executable, "-m", "quadstack.cli", "gcs", "--connect",
                                 f"udpin:127.0.0.1:{mavlink_port}", "--port", str(web_port), "--telemetry-log",
                                 str(telemetry)], "quadstack gcs: open")
    yield sitl, f"http://127.0.0.1:{web_port}"
    gcs.terminate()
    assert gcs.wait(timeout=60) == 0, output.finish()
    _check_telemetry_log(telemetry)


def _check_telemetry_log(path: Path) -> None:
    """The ground station recorded what it heard: vehicle 1's heartbeats, poses and the ACKs of the page's
    commands, in a complete MCAP file."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/mavlink/1/HEARTBEAT"] > 10 and counts["/mavlink/1/LOCAL_POSITION_NED"] > 500
    assert counts["/mavlink/1/COMMAND_ACK"] >= 2


def _vehicle_client(sitl):
    """A second MAVLink client talking to vehicle 1's own port (it answers every peer)."""
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sitl.vehicle_port(1)}", source_system=254, source_component=190)
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    m.wait_heartbeat(timeout=60)
    return m


def _read_param(m, name: str, timeout: float = 60.0) -> float:
    """PARAM_REQUEST_READ by name, asked again every second of wall time until the value comes."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m.mav.param_request_read_send(1, 1, name.encode(), -1)
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if msg is not None and msg.param_id == name:
            return msg.param_value
    raise TimeoutError(name)


def _prearm_ok(m) -> bool:
    msg = m.recv_match(type="SYS_STATUS", blocking=True, timeout=1)
    return msg is not None and bool(msg.onboard_control_sensors_health & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK)


def _vehicle_pixels(png: Path) -> int:
    """Pixels of vehicle 1's colour (matplotlib's blue, 31 119 180, under the scene's lighting) in the 3D view,
    away from the panel and the axis gizmo. Nothing else in the scene has that hue (the room is grey), and
    the view's labels are drawn in WebGL, so the picture is the proof that the vehicle is drawn."""
    import matplotlib.image

    image = matplotlib.image.imread(png)[:780, 120:1000, :3] * 255
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return int(((b - r > 50) & (g - r > 25) & (b - g > 20)).sum())


def test_page_tunes_and_flies_the_vehicle(system):
    from playwright.sync_api import sync_playwright

    sitl, url = system
    ARTIFACTS.mkdir(exist_ok=True)
    names = [m["name"] for m in ParamRegistry().metadata()]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(PAGE_TIMEOUT_MS)
        page.goto(url)
        page.get_by_text("on ground").first.wait_for()  # the vehicle's row in the status table
        page.screenshot(path=ARTIFACTS / "gcs-overview.png")
        page.get_by_label("Camera", exact=True).click()
        page.get_by_role("option", name="follow").click()

        def followed() -> bool:  # the camera has moved to vehicle 1: it is drawn large
            page.screenshot(path=ARTIFACTS / "gcs-vehicle.png")
            return _vehicle_pixels(ARTIFACTS / "gcs-vehicle.png") > 100

        wait_until(followed, 60, interval=0.5, what="vehicle 1 drawn large by the follow camera")

        page.get_by_role("tab", name="Parameters").click()
        page.get_by_role("button", name="Download all").click()
        for group in dict.fromkeys(n.split("_")[0] for n in names):
            page.get_by_text(group, exact=True).first.click()
        for name in names:
            wait_until(lambda: page.get_by_label(name, exact=True).count() == 1, 60, what=f"one field {name}")
        wait_until(lambda: page.get_by_label("BS_POS_A1", exact=True).is_enabled(), 60)
        field = page.get_by_label("BS_POS_A1", exact=True)
        field.fill("0.8")  # viser's number input sends the value as it changes; no Enter needed (and once the
        # vehicle confirms, the label becomes "BS_POS_A1 *": changed from its default)
        page.get_by_text("confirmed by the vehicle").wait_for()
        page.screenshot(path=ARTIFACTS / "gcs-parameters.png")
        m = _vehicle_client(sitl)
        assert abs(_read_param(m, "BS_POS_A1") - 0.8) < 1e-6

        page.get_by_role("tab", name="Commands").click()
        wait_until(lambda: _prearm_ok(m), 120, interval=0, what="pre-arm check passed")  # the estimator converged
        page.get_by_role("button", name="Arm", exact=True).click()
        page.get_by_text("arm**: accepted").or_(page.get_by_text("arm: accepted")).first.wait_for()
        page.get_by_role("button", name="Take off", exact=True).click()

        def altitude():
            msg = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
            return msg is not None and msg.relative_alt > 1000

        wait_until(altitude, 120, interval=0.0, what="1 m above home")
        page.screenshot(path=ARTIFACTS / "gcs-flying.png")
        page.get_by_role("tab", name="Tuning").click()
        page.locator(".uplot").first.wait_for()  # the setpoint-against-estimate plot
        time.sleep(1.0)  # for the screenshot only: the plot fills in
        page.screenshot(path=ARTIFACTS / "gcs-tuning.png")

        page.get_by_role("tab", name="Missions").click()
        page.get_by_role("button", name="Pentagon preset").click()
        page.get_by_role("button", name="Upload plan").click()
        page.get_by_text("uploaded 8 items").or_(page.get_by_text("uploaded** 8 items")).first.wait_for()
        page.screenshot(path=ARTIFACTS / "gcs-mission.png")
        assert _mission_count(m) == 8  # read back over MAVLink by a second client
        browser.close()


def _mission_count(m, timeout: float = 60.0) -> int:
    """MISSION_REQUEST_LIST, asked again every second of wall time until the COUNT comes."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m.mav.mission_request_list_send(1, 1)
        msg = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=1)
        if msg is not None:
            m.mav.mission_ack_send(1, 1, 0)
            return msg.count
    raise TimeoutError("MISSION_COUNT")

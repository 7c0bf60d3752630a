"""`quadstack replay` in a real headless browser: moving the timeline to a time puts the vehicle at the
pose the log holds for that time (read from the websocket frames chromium receives), the overlaid second
log is drawn too, and jumping to an event moves the cursor there. Screenshot in test-artifacts/."""

import sys
import time

import numpy as np
import pytest
from sitl_helpers import free_tcp_port, start_process, wait_until
from test_browser import ARTIFACTS, BROWSER_ARGS, CHROMIUM, PAGE_TIMEOUT_MS

from flightstack.mission import ItemKind, MissionItem
from groundstation.replay_track import ReplayTrack
from logs.reader import FlightLog
from quadstack.bench.viser_frames import decode_frame
from quadstack.flight_log import FlightLogger
from quadstack.lockstep import LockstepVehicle


def logged_flight(path, seed: int, east: float):
    """12 s: take-off to 1.5 m, then a waypoint `east` m east; BS_POS_A1 changed at 8 s."""
    vehicle = LockstepVehicle(np.random.SeedSequence(seed))
    logger = FlightLogger(path, seed, 1, None, vehicle.stack.params, vehicle.time_ns)
    logger.status("HOLD", False, "ON_GROUND", None)
    for k in range(1200):
        if k == 100:
            items = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.5), 0.0), MissionItem.waypoint(east, 0.0, 1.5, 0.0, 1)]
            vehicle.stack.start_mission(items)
            logger.mission(items)
            logger.status("MISSION", True, "TAKEOFF", None)
        if k == 800:
            vehicle.stack.params.set("BS_POS_A1", 0.8)
        vehicle.step()
        logger.step(vehicle)
    logger.close()
    return path


@pytest.fixture
def replay(tmp_path):
    a, b = logged_flight(tmp_path / "a.mcap", 1, 1.0), logged_flight(tmp_path / "b.mcap", 2, -1.0)
    port = free_tcp_port()
    proc, output = start_process([sys.executable, "-m", "quadstack.cli", "replay", str(a), str(b), "--port",
                                  str(port)], "quadstack replay: open")
    yield f"http://127.0.0.1:{port}", a
    proc.terminate()
    assert proc.wait(timeout=60) == 0, output.finish()


def test_timeline_moves_the_vehicle_to_the_logged_pose(replay):
    from playwright.sync_api import sync_playwright

    url, log_path = replay
    track = ReplayTrack(FlightLog(log_path), "a")
    positions: dict[str, list] = {}

    def on_frame(payload):
        if not isinstance(payload, str):
            for m in decode_frame(payload):
                if m.get("type") == "SetPositionMessage" and str(m.get("name", "")).startswith("/vehicles/"):
                    positions.setdefault(m["name"], []).append(tuple(m["position"]))

    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(PAGE_TIMEOUT_MS)
        page.on("websocket", lambda ws: ws.on("framereceived", on_frame))
        page.goto(url)
        page.get_by_role("button", name="Jump to event").wait_for()
        time_input = page.locator("input.mantine-NumberInput-input").first  # the timeline slider's number box
        for t in (9.5, 4.25):
            expected = tuple(float(c) for c in track.frame(t).position)
            positions.clear()
            time_input.fill(str(t))
            time_input.press("Enter")
            # page.wait_for_timeout, not time.sleep: sync Playwright delivers websocket events only inside its calls
            def at_expected() -> bool:
                return any(np.allclose(q, expected, atol=1e-6) for q in positions.get("/vehicles/1", []))

            end = time.monotonic() + 60
            while time.monotonic() < end and not (at_expected() and positions.get("/vehicles/2")):
                page.wait_for_timeout(50)
            assert at_expected(), f"the browser never got vehicle 1 at {expected} for t = {t} s"
            assert positions.get("/vehicles/2"), "the second log is drawn too"
        assert np.linalg.norm(np.subtract(track.frame(9.5).position, track.frame(4.25).position)) > 0.3
        time.sleep(1.0)  # for the screenshot only: the browser draws the frame
        page.screenshot(path=ARTIFACTS / "replay.png")

        page.get_by_label("Event", exact=True).click()
        page.get_by_role("option", name="BS_POS_A1").first.click()
        page.get_by_role("button", name="Jump to event").click()
        wait_until(lambda: abs(float(time_input.input_value()) - 8.02) < 0.05, 60, what="the cursor at the event")
        browser.close()

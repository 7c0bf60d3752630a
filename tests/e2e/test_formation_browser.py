"""The group operator's view and the Formation tab in headless chromium against a live SITL of 2 and of 25
vehicles: with the vehicles on the ground the Vehicles and Commands tabs take a click within Playwright's
default timeout (vehicles that stand still are not redrawn, so the page is not kept busy; the click times are
printed), vehicle 1 draws large enough to see, its tuning plot draws the estimate without a setpoint, a change
planned in the page for the connected vehicles is previewed (starts and targets drawn), and after "Arm and take
off all" the page keeps receiving every hovering vehicle's pose while the preview plays (the rate is printed).
Screenshots go to test-artifacts/formation-*.png."""

import sys
import time

import pytest
from sitl_helpers import free_tcp_port, free_udp_port, start_process, stop_process, wait_until
from test_browser import ARTIFACTS, BROWSER_ARGS, CHROMIUM, PAGE_TIMEOUT_MS, _vehicle_pixels

from quadstack.bench.gcs import FrameReader, pose_rates

CLICK_TIMEOUT_MS = 30_000  # Playwright's default: the page once failed even 60 s here, redrawn all the time


def _pixels(png, rgb, tolerance=40) -> int:
    """Pixels of the 3D view (left of the panel) within tolerance of an RGB colour."""
    import matplotlib.image
    import numpy as np

    image = matplotlib.image.imread(png)[:, :1000, :3] * 255
    return int((np.abs(image - np.array(rgb)).max(axis=2) < tolerance).sum())


#: The suite runs 2 vehicles; the ground station with 25: tests/e2e/test_gcs_fleet_browser.py.
@pytest.mark.parametrize("vehicles", [2])
def test_formation_tab_and_a_steady_panel(start_sitl, vehicles):
    from playwright.sync_api import sync_playwright

    mavlink_port, web_port = free_udp_port(), free_tcp_port()
    start_sitl(vehicles=vehicles, speed=1.0, gcs_ports=[mavlink_port])
    gcs, output = start_process([sys.executable, "-m", "quadstack.cli", "gcs", "--connect",
                                 f"udpin:127.0.0.1:{mavlink_port}", "--port", str(web_port)], "quadstack gcs: open")
    ARTIFACTS.mkdir(exist_ok=True)
    frames, reader = [], FrameReader()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(PAGE_TIMEOUT_MS)
            page.on("websocket", lambda ws: ws.on("framereceived", lambda f: frames.append(
                (time.monotonic(), reader.summarize(f)))))
            page.goto(f"http://127.0.0.1:{web_port}")
            wait_until(lambda: page.get_by_role("cell", name="on ground", exact=True).count() == vehicles, 120,
                       interval=0.5, what="every vehicle's row in the status table")
            clicks = []
            for _ in range(3):
                for tab in ("Commands", "Vehicles"):
                    started = time.monotonic()
                    page.get_by_role("tab", name=tab).click(timeout=CLICK_TIMEOUT_MS)
                    clicks.append(round(time.monotonic() - started, 2))
            print(f"\n{vehicles} vehicles on the ground: Commands/Vehicles tab clicks took {clicks} s")
            page.screenshot(path=ARTIFACTS / f"formation-{vehicles}-overview.png")
            # vehicle 1 at 2.5x its size: the fleet view's batched model (lit translucent rotors) measured 130-150
            assert _vehicle_pixels(ARTIFACTS / f"formation-{vehicles}-overview.png") > 100

            page.get_by_role("tab", name="Tuning").click()
            page.locator(".uplot").first.wait_for()

            def estimate_drawn() -> bool:  # the estimate's blue line in the plot, with no setpoint
                page.locator(".uplot").first.screenshot(path=ARTIFACTS / f"formation-{vehicles}-tuning.png")
                return _pixels(ARTIFACTS / f"formation-{vehicles}-tuning.png", (31, 119, 180), 60) > 100

            wait_until(estimate_drawn, 60, interval=0.5, what="the estimate drawn for a vehicle on the ground")

            page.get_by_role("tab", name="Formation").click()
            page.get_by_role("button", name="Plan", exact=True).click()
            page.get_by_text("; safe").first.wait_for()
            page.get_by_label("Play", exact=True).check()
            page.get_by_text("Fig. 4.18").first.wait_for()
            shot = ARTIFACTS / f"formation-{vehicles}-preview.png"
            wait_until(lambda: page.screenshot(path=shot) and _pixels(shot, (220, 30, 30)) > 50
                       and _pixels(shot, (30, 90, 230)) > 50, 60, interval=0.5, what="starts and targets drawn")

            page.get_by_role("button", name="Arm and take off all").click()
            page.get_by_role("tab", name="Vehicles").click()  # the status table: hidden cells are not counted
            wait_until(lambda: page.get_by_role("cell", name="in air", exact=True).count() == vehicles, 300,
                       interval=1.0, what="every vehicle in the air")
            page.get_by_role("tab", name="Formation").click()
            page.get_by_label("Play", exact=True).check()
            t0 = time.monotonic()
            page.wait_for_timeout(5000)  # the measurement's window: the preview plays, every vehicle hovers
            t1 = time.monotonic()
            page.screenshot(path=ARTIFACTS / f"formation-{vehicles}-flying.png")
            rates = pose_rates(frames, t0, t1, list(range(1, vehicles + 1)))
            print(f"\n{vehicles} vehicles hovering, preview playing: pose updates per vehicle min "
                  f"{rates['pose_hz_min']} median {rates['pose_hz_median']} Hz, {rates['ws_frames_per_s']} websocket "
                  f"frames/s, {rates['ws_kbytes_per_s']} kB/s")
            assert rates["pose_hz_min"] >= 10.0
            browser.close()
    finally:
        stop_process(gcs)
        output.finish()

"""The ground station with 25 vehicles (`quadstack sitl --vehicles 25`) in headless chromium: on the ground and
with all 25 hovering, the Vehicles, Commands, Parameters and Formation tabs each take a click within Playwright's
default timeout, every vehicle is drawn, and the page receives every vehicle's pose at a rate that follows the
telemetry. The floor is loose and relative, so that it holds on a busy machine: a machine too busy for the SITL
slows its simulated time, and with it the poses there are to show, so the rate the page gets is compared with
min(the scene's frame rate, the rate of poses the SITL's clock allows; vehicle 1's ATTITUDE times, heard by
the socket that took the vehicles off). Click times and rates are printed;
screenshots go to test-artifacts/fleet-*.png."""

import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as M
from sitl_helpers import free_tcp_port, free_udp_port, start_process, stop_process, wait_until
from test_browser import ARTIFACTS, BROWSER_ARGS, CHROMIUM, PAGE_TIMEOUT_MS

from groundstation.app import FRAME_HZ
from groundstation.link import STREAM_RATES_HZ
from quadstack.bench.gcs import Fleet, FrameReader, pose_rates, take_off_all

VEHICLES = 25
TABS = ("Commands", "Vehicles", "Parameters", "Formation", "Vehicles")
CLICK_TIMEOUT_MS = 30_000  # Playwright's default
POSE_HZ = STREAM_RATES_HZ[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED]  # Hz of simulated time, every vehicle
WINDOW_S = 10.0


def _fleet_drawn(png) -> bool:
    """Many coloured vehicles in the 3D view (left of the panel, below the software-WebGL notice, right of the axis
    gizmo): at least 2500 saturated pixels over at least 6 of 12 hues. The room is grey and its labels black;
    the 25 vehicles at 2.5x their size measured 4400 such pixels over 9 hues, an empty room none."""
    import matplotlib.colors
    import matplotlib.image

    image = matplotlib.image.imread(png)[160:, 100:1000, :3]
    saturated = image.max(axis=2) - image.min(axis=2) > 40 / 255
    hues = np.histogram(matplotlib.colors.rgb_to_hsv(image)[..., 0][saturated], bins=12, range=(0.0, 1.0))[0]
    return int(saturated.sum()) >= 2500 and int((hues > 50).sum()) >= 6


def test_twenty_five_vehicles_followed_and_every_tab_clickable(start_sitl):
    from playwright.sync_api import sync_playwright

    mavlink_port, web_port = free_udp_port(), free_tcp_port()
    sitl = start_sitl(vehicles=VEHICLES, speed=1.0, gcs_ports=[mavlink_port])
    gcs, output = start_process([sys.executable, "-m", "quadstack.cli", "gcs", "--connect",
                                 f"udpin:127.0.0.1:{mavlink_port}", "--port", str(web_port), "--no-telemetry-log"],
                                "quadstack gcs: open")
    ARTIFACTS.mkdir(exist_ok=True)
    reader, frames = FrameReader(), []
    fleet = Fleet({sid: sitl.vehicle_port(sid) for sid in range(1, VEHICLES + 1)})
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(PAGE_TIMEOUT_MS)
            page.on("websocket", lambda ws: ws.on("framereceived", lambda f: frames.append(
                (time.monotonic(), reader.summarize(f)))))
            page.goto(f"http://127.0.0.1:{web_port}")

            def pump(seconds: float) -> None:
                """Let the page's events in: Playwright delivers them while it waits."""
                page.wait_for_timeout(seconds * 1000)

            def rows(landed: str) -> bool:
                pump(0.5)
                return page.get_by_role("cell", name=landed, exact=True).count() == VEHICLES

            def click_every_tab(when: str) -> list[float]:
                times = []
                for tab in TABS:
                    started = time.monotonic()
                    page.get_by_role("tab", name=tab).click(timeout=CLICK_TIMEOUT_MS)
                    times.append(round(time.monotonic() - started, 2))
                    page.screenshot(path=ARTIFACTS / f"fleet-{when}-{tab.lower()}.png")
                print(f"\n{VEHICLES} vehicles {when}: {'/'.join(TABS)} tab clicks took {times} s")
                return times

            wait_until(lambda: rows("on ground"), 240, interval=0, what="every vehicle's row in the status table")
            shot = ARTIFACTS / "fleet-on-ground.png"
            wait_until(lambda: page.screenshot(path=shot) and _fleet_drawn(shot), 120, interval=0.5,
                       what="the fleet drawn")
            click_every_tab("on-ground")

            take_off_all(fleet, pump, 120)
            wait_until(lambda: rows("in air"), 300, interval=0, what="every vehicle in the air")
            pump(3.0)  # the climb to 1.5 m done
            sim0, t0 = fleet.sim_time(1), time.monotonic()
            while time.monotonic() < t0 + WINDOW_S:
                pump(0.25)
                sim1, t1 = fleet.sim_time(1), time.monotonic()
            rates = pose_rates(frames, t0, t1, list(range(1, VEHICLES + 1)))
            speed = (sim1 - sim0) / (t1 - t0)  # simulated seconds per wall second
            expected = min(FRAME_HZ, POSE_HZ * speed)
            print(f"\n{VEHICLES} vehicles hovering: poses per vehicle min {rates['pose_hz_min']} median "
                  f"{rates['pose_hz_median']} Hz in the page, the SITL at {speed:.2f}x real time (so at most "
                  f"{expected:.1f} Hz), {rates['ws_frames_per_s']} websocket frames/s, {rates['ws_kbytes_per_s']} kB/s")
            shot = ARTIFACTS / "fleet-flying.png"
            page.screenshot(path=shot)
            assert _fleet_drawn(shot)
            assert rates["pose_hz_min"] >= 0.5 * expected
            click_every_tab("flying")
            browser.close()
    finally:
        fleet.close()
        stop_process(gcs)
        output.finish()

"""`quadstack bench replay [--minutes 10] [--log FILE]`: seeking in a long flight log, as the replay view does.

A log of `minutes` of flight is written first (the pentagon flown over and over, every control step
logged) unless one is given. The replay app then serves it and a headless chromium opens the page. For
random times: the server's seek (find the step, move the vehicle, its trail, setpoint, status table and
tuning plot, queue the scene messages) is timed, and so is the time until the browser has received the
vehicle's new position (decoded from viser's websocket frames, quadstack.bench.viser_frames). Target: <= 0.2 s.
Also reported: the time to load the log.
"""

import json
import math
import shutil
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from quadstack.bench.harness import free_port, launch_chromium
from quadstack.bench.viser_frames import decode_frame

SEEKS = 20
TARGET_S = 0.2


def long_flight_log(path: Path, minutes: float, seed: int = 1) -> Path:
    """Take off, fly the pentagon's waypoints round and round for about `minutes`, land; logged."""
    from flightstack.mission import ItemKind, Pentagon
    from quadstack.flight_log import FlightLogger
    from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle, compile_kernels

    compile_kernels()
    vehicle = LockstepVehicle(seed)
    stack = vehicle.stack
    items = Pentagon().items(tuple(vehicle.world.state[0:2]), stack.params["MIS_TAKEOFF_ALT"])
    laps = max(1, math.ceil(minutes * 60.0 / 190.0))  # one lap of waypoints takes about 190 s
    waypoints = [it for it in items if it.kind is ItemKind.WAYPOINT]
    plan = [items[0], *waypoints * laps, items[-1]]
    logger = FlightLogger(path, seed, 1, None, stack.params, vehicle.time_ns)
    steps = int(minutes * 60e9 / CONTROL_PERIOD_NS)
    for k in range(steps):
        if k == 200:
            stack.start_mission(plan)
            logger.mission(plan)
        vehicle.step()
        logger.step(vehicle)
    logger.close()
    return path


def measure(minutes: float = 10.0, log: Path | None = None, seed: int = 1) -> dict:
    from playwright.sync_api import sync_playwright

    from groundstation.replay import ReplayApp

    tmp = Path(tempfile.mkdtemp(prefix="quadstack-bench-replay-"))
    try:
        if log is None:
            started = time.perf_counter()
            log = long_flight_log(tmp / "long.mcap", minutes, seed)
            write_s = time.perf_counter() - started
        else:
            write_s = None
        started = time.perf_counter()
        port = free_port(socket.SOCK_STREAM)
        app = ReplayApp([log], port=port)
        load_s = time.perf_counter() - started
        threading.Thread(target=app.run, daemon=True).start()
        received: list[tuple[float, tuple]] = []
        lock = threading.Lock()

        def on_frame(payload) -> None:
            if isinstance(payload, str):
                return
            now = time.perf_counter()
            for m in decode_frame(payload):
                if m.get("type") == "SetPositionMessage" and m.get("name") == "/vehicles/1":
                    with lock:
                        received.append((now, tuple(m["position"])))

        rng = np.random.default_rng(seed)
        server_s, browser_s = [], []
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("websocket", lambda ws: ws.on("framereceived", on_frame))
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_text("Replay").first.wait_for(timeout=30_000)
            time.sleep(2.0)
            track = app.tracks[0]
            for t in rng.uniform(track.start_s, track.end_s, SEEKS):
                expected = tuple(float(c) for c in track.frame(t).position)
                with lock:
                    received.clear()
                t0 = time.perf_counter()
                app.seek(float(t))
                server_s.append(time.perf_counter() - t0)
                deadline = t0 + 5.0
                arrival = None
                while arrival is None and time.perf_counter() < deadline:
                    page.wait_for_timeout(2)
                    with lock:
                        arrival = next((ts for ts, pos in received if np.allclose(pos, expected, atol=1e-6)), None)
                browser_s.append(arrival - t0 if arrival is not None else math.inf)
            browser.close()
        app.stop()
        app.close()
        return {"bench": "replay", "log_minutes": round(app.end_s / 60.0, 2), "log_bytes": Path(log).stat().st_size,
                "write_s": None if write_s is None else round(write_s, 2), "load_s": round(load_s, 2),
                "seeks": SEEKS, "server_seek_ms_median": round(1000 * statistics.median(server_s), 2),
                "server_seek_ms_max": round(1000 * max(server_s), 2),
                "browser_received_ms_median": round(1000 * statistics.median(browser_s), 1),
                "browser_received_ms_max": round(1000 * max(browser_s), 1),
                "target_ms": 1000 * TARGET_S, "met": max(browser_s) <= TARGET_S}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def add_arguments(parser) -> None:
    parser.add_argument("--minutes", type=float, default=10.0, help="minutes of flight log (default 10)")
    parser.add_argument("--log", metavar="FILE", help="a flight log to seek in instead of a new one")
    parser.add_argument("--seed", type=int, default=1, help="seed of the flight and the seek times (default 1)")


def run(args) -> int:
    print(json.dumps(measure(args.minutes, Path(args.log) if args.log else None, args.seed)))
    return 0

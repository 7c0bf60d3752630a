"""`quadstack bench gcs`: the browser ground station measured where it matters, in a real browser.

The SITL (`quadstack sitl --vehicles N --speed 1`) and the ground station (`quadstack gcs`) run as their
own processes, as a user starts them; a headless Chromium driven by Playwright opens the page.

- pose rate: every websocket frame the browser receives is decoded (viser's wire format, see
  `decode_frame`) and, per vehicle, the frames that change its model's pose counted (`FrameReader`: its row
  of the fleet's batched hull node).
  Once all N vehicles are in the scene this process arms them and takes them off to 1.5 m over MAVLink
  (each vehicle's own port answers any peer), then counts over `seconds` with the default camera, every
  vehicle in view. Reported: position updates per second per vehicle (min / median / max over vehicles)
  and the websocket's bytes per second (target >= 30 Hz each with 25 vehicles).
- tab clicks: the Vehicles, Commands, Parameters and Formation tabs clicked, the vehicles flying, each timed
  (target: within Playwright's default 30 s timeout; the page's waits here allow PAGE_TIMEOUT_MS).
- parameter confirmation: Parameters tab, "Download all", then WPT_RADIUS edited in the page 10 times;
  measured in the page's clock (performance.now()) from the edit's `input` event (which is when viser's
  number input sends the value; Enter comes after it) until the page's text shows
  "WPT_RADIUS = value: confirmed" (a MutationObserver). Target <= 300 ms on loopback. Also reported: the
  app's own figure from the page text ("confirmed by the vehicle in N ms": its on_update callback to the
  vehicle's echo), and edits never confirmed (a lost edit fails the target).
- page_animation_frames_per_s: requestAnimationFrame callbacks per second during the pose window. viser's
  client applies queued messages once per animation frame, so this bounds what the page can show.
- sitl_real_time_factor: vehicle 1's simulated seconds per wall second in the pose window. A machine too busy
  for the SITL slows its clock, and the poses there are to show with it (50 Hz of simulated time).
"""

import contextlib
import json
import math
import os
import re
import socket
import statistics
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from groundstation.fleet_view import HULL_NODE, LABEL_PREFIX
from quadstack.bench.harness import Process, free_port, launch_chromium, quadstack_command, quietly
from quadstack.bench.viser_frames import decode_frame

PARAM = "WPT_RADIUS"
PARAM_VALUES = [0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6]  # default 0.1, step 0.01
TAKEOFF_M = 1.5
POSE_TARGET_HZ = 30.0
CONFIRM_TARGET_MS = 300.0
CONFIRM_TIMEOUT_S = 5.0
TABS = ("Vehicles", "Commands", "Parameters", "Formation")
CLICK_TARGET_S = 30.0  # Playwright's default timeout
PAGE_TIMEOUT_MS = 120_000  # the page's waits: a busy machine renders it slowly, and each click is measured


# ----- what the frames carry for the vehicles -----
def _vehicle_id(name) -> int | None:
    """System id of a vehicle's label anchor "/vehicles/{id}" (not its children), else None."""
    if not isinstance(name, str) or not name.startswith(LABEL_PREFIX):
        return None
    rest = name[len(LABEL_PREFIX):]
    return int(rest) if rest.isdigit() else None


@dataclass
class FrameSummary:
    """What one frame carries for the vehicles' models."""

    nbytes: int
    messages: int = 0
    positions: Counter = field(default_factory=Counter)  # system id -> position updates
    orientations: Counter = field(default_factory=Counter)  # system id -> orientation updates
    created: set = field(default_factory=set)  # system ids whose label anchor was (re)created
    last_position: dict = field(default_factory=dict)  # system id -> (x, y, z) last sent


class FrameReader:
    """Reads the page's websocket frames in order and counts, per vehicle, the poses its model receives.

    The live fleet is drawn by batched nodes whose rows are the vehicles in ascending system id
    (groundstation.fleet_view): a vehicle's pose update is its row of the hull node's `batched_positions`
    (`batched_wxyzs` for orientation) changed from the one before; the node's creation sets the rows, for the
    vehicles whose label anchors "/vehicles/{id}" came before it."""

    def __init__(self):
        self.system_ids: set[int] = set()  # label anchors seen
        self.rows: list[int] = []  # system id of each hull row
        self._last = {"batched_positions": None, "batched_wxyzs": None}

    def summarize(self, frame: bytes | str) -> FrameSummary:
        if isinstance(frame, str):  # viser sends binary frames only; a text frame carries no scene update
            return FrameSummary(len(frame.encode()))
        out = FrameSummary(len(frame))
        for m in decode_frame(frame):
            out.messages += 1
            kind, name = m.get("type"), m.get("name")
            sid = _vehicle_id(name)
            if sid is not None and kind == "FrameMessage":
                self.system_ids.add(sid)
                out.created.add(sid)
            if name != HULL_NODE:
                continue
            if kind == "BatchedMeshesMessage":
                self.rows = sorted(self.system_ids)
                self._last = {"batched_positions": None, "batched_wxyzs": None}
                arrays = m["props"]
            elif kind == "SceneNodeUpdateMessage" and isinstance(m.get("updates"), dict):
                arrays = m["updates"]
            else:
                continue
            for prop, width, counter in (("batched_positions", 3, out.positions),
                                         ("batched_wxyzs", 4, out.orientations)):
                if prop not in arrays:
                    continue
                rows = np.asarray(arrays[prop], np.float32).reshape(-1, width)
                last = self._last[prop]
                changed = (np.ones(len(rows), bool) if last is None or last.shape != rows.shape
                           else np.any(rows != last, axis=1))
                self._last[prop] = rows
                for k in np.flatnonzero(changed[:len(self.rows)]):
                    counter[self.rows[k]] += 1
                    if width == 3:
                        out.last_position[self.rows[k]] = tuple(float(x) for x in rows[k])
        return out


def pose_rates(frames: list[tuple[float, FrameSummary]], t0: float, t1: float, vehicles) -> dict:
    """Per-vehicle update rates (Hz) and websocket throughput over the frames received in [t0, t1)."""
    span = t1 - t0
    if span <= 0:
        raise ValueError("empty window")
    window = [s for t, s in frames if t0 <= t < t1]
    positions, orientations = Counter(), Counter()
    for s in window:
        positions.update(s.positions)
        orientations.update(s.orientations)
    hz = [positions[v] / span for v in vehicles]
    orient_hz = [orientations[v] / span for v in vehicles]
    return {
        "pose_hz": {v: round(h, 2) for v, h in zip(vehicles, hz)},
        "pose_hz_min": round(min(hz), 2),
        "pose_hz_median": round(statistics.median(hz), 2),
        "pose_hz_max": round(max(hz), 2),
        "orientation_hz_median": round(statistics.median(orient_hz), 2),
        "ws_frames_per_s": round(len(window) / span, 1),
        "ws_messages_per_s": round(sum(s.messages for s in window) / span, 1),
        "ws_kbytes_per_s": round(sum(s.nbytes for s in window) / span / 1000, 1),
    }


# ----- MAVLink: arm and take off every vehicle -----
class Fleet:
    """One UDP socket talking to every vehicle's own port (each vehicle answers whoever talks to it)."""

    def __init__(self, ports: dict[int, int]):
        from pymavlink.dialects.v20 import common as M

        self.M, self.ports = M, ports
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = M.MAVLink(None, srcSystem=254, srcComponent=190)
        self.parsers: dict = {}
        self._sim_time: dict[int, float] = {}

    def send(self, sid: int, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.ports[sid]))
        self.mav.seq = (self.mav.seq + 1) % 256

    def command(self, sid: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(sid, self.mav.command_long_encode(sid, 1, command, 0, *p))

    def sim_time(self, sid: int) -> float | None:
        """Vehicle sid's latest simulated time (s: the time_boot_ms of its ATTITUDE, sent to this socket since it
        first talked to the vehicle), None before one; every other vehicle's datagrams are read and dropped."""
        address = ("127.0.0.1", self.ports[sid])
        if address not in self.parsers:
            self.parsers[address] = self.M.MAVLink(None)
            self.parsers[address].robust_parsing = True
        parser = self.parsers[address]
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            if addr == address:
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "ATTITUDE":
                        self._sim_time[sid] = m.time_boot_ms / 1000.0
        return self._sim_time.get(sid)

    def poll(self) -> list:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue
            parser = self.parsers.get(addr)
            if parser is None:
                parser = self.parsers[addr] = self.M.MAVLink(None)
                parser.robust_parsing = True
            out += [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        self.sock.close()


def take_off_all(fleet: Fleet, pump, timeout: float) -> float:
    """Arm (retried until the pre-arm check passes) and NAV_TAKEOFF to TAKEOFF_M, every vehicle at once;
    `pump` keeps the browser's events flowing meanwhile. Returns the seconds it took."""
    M = fleet.M
    nan = math.nan
    start = time.monotonic()
    stage = {sid: "arm" for sid in fleet.ports}
    next_send = dict.fromkeys(fleet.ports, 0.0)
    hb = fleet.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    for sid in fleet.ports:
        fleet.send(sid, hb)
    while any(s != "done" for s in stage.values()):
        now = time.monotonic()
        if now - start > timeout:
            raise RuntimeError(f"take-off not accepted within {timeout:.0f} s: {stage}")
        for sid, s in stage.items():
            if s != "done" and now >= next_send[sid]:
                next_send[sid] = now + 0.5
                if s == "arm":
                    fleet.command(sid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                else:
                    fleet.command(sid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, TAKEOFF_M)
        for msg in fleet.poll():
            sid = msg.get_srcSystem()
            if msg.get_type() != "COMMAND_ACK" or sid not in stage:
                continue
            ok = msg.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS)
            if stage[sid] == "arm" and msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ok:
                stage[sid], next_send[sid] = "takeoff", 0.0
            elif stage[sid] == "takeoff" and msg.command == M.MAV_CMD_NAV_TAKEOFF and ok:
                stage[sid] = "done"
        pump(0.02)
    return time.monotonic() - start


# ----- the page -----
_PAGE_PROBE = """([uuid, expected]) => {
  if (!window.__qsBench) {
    const b = window.__qsBench = {};
    document.addEventListener("input", (e) => {
      if (e.target && e.target.id === b.uuid && b.edit === null) b.edit = performance.now();
    }, true);
    new MutationObserver(() => {
      if (b.confirmed !== null || !b.expected) return;
      const text = document.body.textContent, at = text.indexOf(b.expected);
      if (at >= 0) {
        b.confirmed = performance.now();
        b.text = text.slice(at, at + b.expected.length + 40);
      }
    }).observe(document.body, {childList: true, subtree: true, characterData: true});
  }
  Object.assign(window.__qsBench, {uuid, expected, edit: null, confirmed: null, text: null});
}"""


#: requestAnimationFrame callbacks the page's main thread manages: viser's client applies the queued scene
#: (and, in a batch with scene messages, GUI) messages once per animation frame
_COUNT_ANIMATION_FRAMES = """() => { window.__qsFrames = 0;
  const tick = () => { window.__qsFrames++; requestAnimationFrame(tick); }; requestAnimationFrame(tick); }"""

_STATUS_TEXT = """(name) => { const t = document.body.textContent, at = t.lastIndexOf(name + " =");
  return at >= 0 ? t.slice(at, at + 80) : null; }"""


def _param_confirm_times(page, repeats: int) -> tuple[list[float], list[float], list[str]]:
    """For `repeats` edits of PARAM: page-clock ms from each edit to the page showing it confirmed, the ms
    the app itself reports (its on_update callback to the vehicle's echo), and what the page showed for
    each edit not confirmed within CONFIRM_TIMEOUT_S."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

    page.get_by_role("tab", name="Parameters").click()
    page.get_by_role("button", name="Download all").click()
    page.get_by_text(PARAM.split("_")[0], exact=True).first.click()  # open its folder
    uuid = page.get_by_label(PARAM, exact=True).get_attribute("id")
    field = page.locator(f'[id="{uuid}"]')  # its label gains " *" once changed from the default
    page.wait_for_function("(id) => { const e = document.getElementById(id); return e && !e.disabled; }",
                           arg=uuid, timeout=30_000)
    page.wait_for_timeout(500)  # the value downloaded from the vehicle is in place
    page_ms, app_ms, lost = [], [], []
    for value in PARAM_VALUES[:repeats]:
        text = f"{value:g}"
        page.evaluate(_PAGE_PROBE, [uuid, f"{PARAM} = {text}: confirmed"])
        # viser's number input sends the value on its input event (fill); Enter, as a person would press
        # it, comes after that and sends nothing more, so the clock starts at the input event
        field.fill(text)
        field.press("Enter")
        try:
            page.wait_for_function("() => window.__qsBench.confirmed !== null", timeout=CONFIRM_TIMEOUT_S * 1000)
        except PlaywrightTimeoutError:
            lost.append(f"{PARAM} = {text}: the page shows {page.evaluate(_STATUS_TEXT, PARAM)!r}, "
                        f"the field {field.input_value()!r}")
            continue
        b = page.evaluate("() => window.__qsBench")
        if b["edit"] is None:
            raise RuntimeError(f"no input event seen on {PARAM}'s field")
        page_ms.append(b["confirmed"] - b["edit"])
        reported = re.search(r"in (\d+) ms", b["text"] or "")
        if reported:
            app_ms.append(float(reported.group(1)))
        page.wait_for_timeout(300)  # the app's refresh after the confirmation settles
    return page_ms, app_ms, lost


def _tab_click_times(page) -> dict[str, float]:
    """Wall seconds each tab takes to click (Playwright's actionability checks: visible, stable over two animation
    frames, receiving the pointer), the vehicles flying."""
    times = {}
    for tab in TABS:
        started = time.monotonic()
        page.get_by_role("tab", name=tab).click()
        times[tab] = round(time.monotonic() - started, 2)
    return times


def measure(vehicles: int = 25, seconds: float = 10.0) -> dict:
    from playwright.sync_api import sync_playwright

    if vehicles < 1 or seconds <= 0:
        raise ValueError("bench gcs wants at least one vehicle and a positive number of seconds")
    mavlink_port, web_port, base_port = free_port(), free_port(socket.SOCK_STREAM), free_port()
    ids = list(range(1, vehicles + 1))
    frames: list[tuple[float, FrameSummary]] = []
    errors: list[str] = []
    reader = FrameReader()

    def on_frame(payload) -> None:
        try:
            frames.append((time.monotonic(), reader.summarize(payload)))
        except Exception as err:  # a frame we cannot read is counted and reported, not fatal here
            errors.append(repr(err))

    with contextlib.ExitStack() as stack:
        data_dir = stack.enter_context(tempfile.TemporaryDirectory(prefix="quadstack-bench-gcs-"))
        sitl = Process("sitl", quadstack_command("sitl", "--vehicles", str(vehicles), "--speed", "1",
                                                 "--base-port", str(base_port),
                                                 "--gcs", f"udp:127.0.0.1:{mavlink_port}", "--data-dir", data_dir))
        stack.callback(sitl.stop)
        gcs = Process("gcs", quadstack_command("gcs", "--connect", f"udpin:127.0.0.1:{mavlink_port}",
                                               "--port", str(web_port)))
        stack.callback(gcs.stop)
        gcs.wait_for_line("quadstack gcs: open", 60)
        sitl.wait_for_line("quadstack sitl:", 180)  # numba kernels compile on a cold cache

        gcs.check()
        p = stack.enter_context(sync_playwright())
        browser = launch_chromium(p)
        stack.callback(quietly, browser.close)  # a crashed browser must not hide the first error
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(PAGE_TIMEOUT_MS)
        page.on("websocket", lambda ws: ws.on("framereceived", on_frame))
        page.goto(f"http://127.0.0.1:{web_port}")

        def pump(s: float) -> None:
            page.wait_for_timeout(s * 1000)
            sitl.check()
            gcs.check()

        def seen() -> set:
            return set().union(*(s.created for _, s in frames)) if frames else set()

        end = time.monotonic() + 60
        while not set(ids) <= seen():
            if time.monotonic() > end:
                raise RuntimeError(f"vehicles in the page: {sorted(seen())} of {ids}; frame errors {errors[:3]}")
            pump(0.1)

        fleet = Fleet({sid: base_port + sid for sid in ids})
        stack.callback(fleet.close)
        takeoff_s = take_off_all(fleet, pump, 90)

        page.evaluate(_COUNT_ANIMATION_FRAMES)
        pump(0.5)
        sim0, t0 = fleet.sim_time(1), time.monotonic()
        while (left := t0 + seconds - time.monotonic()) > 0:
            pump(min(left, 0.25))
            sim1, t1 = fleet.sim_time(1), time.monotonic()
        animation_frames = page.evaluate("() => window.__qsFrames")
        rates = pose_rates(frames, t0, t1, ids)
        last = {}
        for t, s in frames:
            if t < t1:
                last.update(s.last_position)
        airborne = sum(1 for sid in ids if sid in last and last[sid][2] > 0.5)

        clicks = _tab_click_times(page)
        confirm_ms, app_ms, lost = _param_confirm_times(page, len(PARAM_VALUES))

    result = {"bench": "gcs", "vehicles": vehicles, "seconds": seconds}
    result.update({k: v for k, v in rates.items() if k != "pose_hz"})
    result.update({
        "page_animation_frames_per_s": round(animation_frames / (t1 - t0), 1),
        "sitl_real_time_factor": round((sim1 - sim0) / (t1 - t0), 2) if None not in (sim0, sim1) else None,
        "vehicles_airborne": airborne,
        "takeoff_accepted_s": round(takeoff_s, 2),
        "param_confirm_ms_median": round(statistics.median(confirm_ms), 1) if confirm_ms else None,
        "param_confirm_ms_max": round(max(confirm_ms), 1) if confirm_ms else None,
        "param_confirm_app_ms_median": round(statistics.median(app_ms), 1) if app_ms else None,
        "param_edits": len(PARAM_VALUES),
        "param_edits_not_confirmed": len(lost),
        "frame_decode_errors": len(errors),
        "tab_click_s": clicks,
        "load_average": round(os.getloadavg()[0], 1),
        "targets": {"pose_hz_min>=30": rates["pose_hz_min"] >= POSE_TARGET_HZ,
                    "tab_click_s<30": max(clicks.values()) < CLICK_TARGET_S,
                    "param_confirm_ms_max<=300": bool(confirm_ms) and not lost
                    and max(confirm_ms) <= CONFIRM_TARGET_MS},
    })
    if lost:
        result["param_not_confirmed"] = lost
    return result


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=int, default=25, help="vehicles (default 25)")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="seconds of pose counting in the browser (default 10)")


def run(args) -> int:
    print(json.dumps(measure(args.vehicles, args.seconds)))
    return 0

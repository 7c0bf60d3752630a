"""The ground-station app's panels without a browser: the viser server runs on a free port, the panels'
handlers are called as the GUI would call them, and two in-process SITL vehicles answer over loopback
MAVLink. The app's clock follows simulated time (100 steps are 1 s)."""

import math
import socket

import numpy as np
import pytest

from flightstack.params import ParamRegistry
from groundstation.app import GroundStationApp
from groundstation.link import GroundLink
from groundstation.mission_plan import pentagon_plan
from groundstation.param_file import format_qgc, parse
from quadstack.bench.harness import free_base_port
from quadstack.sitl import Sitl


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Harness:
    def __init__(self, tmp_path):
        self.link = GroundLink(("127.0.0.1", 0))
        self.sitl = Sitl(2, speed=0.0, gcs=[f"udp:127.0.0.1:{self.link.address[1]}"], base_port=free_base_port(2),
                         data_dir=tmp_path)
        self.app = GroundStationApp(self.link, ParamRegistry().metadata(), port=free_port(socket.SOCK_STREAM))
        self.t = 0.0
        self.app.clock = lambda: self.t

    def run(self, seconds: float, panels_every: int = 25):
        for k in range(int(round(seconds * 100))):
            self.sitl.step()
            self.t += 0.01
            self.app.step(self.t)
            if k % panels_every == 0:
                self.app.refresh_panels()

    def run_until(self, condition, seconds: float, what: str):
        for _ in range(int(seconds * 10)):
            if condition():
                return
            self.run(0.1)
        raise AssertionError(f"not within {seconds} s: {what}")

    def vehicle(self, system_id: int = 1):
        return self.sitl.vehicles[system_id - 1]

    def close(self):
        self.app.close()
        self.sitl.close()


def test_streams_are_requested_and_vehicles_drawn(gs):
    """On first hearing a vehicle the ground station asks for 50 Hz poses (SET_MESSAGE_INTERVAL, as
    QGroundControl does): over 2 simulated seconds LOCAL_POSITION_NED arrives at 50 Hz, not the default 10."""
    assert gs.app.fleet.system_ids == [1, 2] and gs.app.selected == 1
    before = gs.link.vehicles[1].state.pose_updates
    gs.run(2.0)
    per_second = (gs.link.vehicles[1].state.pose_updates - before) / 2.0
    assert per_second == pytest.approx(100.0, abs=3)  # LOCAL_POSITION_NED 50 Hz + ATTITUDE_QUATERNION 50 Hz
    assert "| 1 | no | HOLD |" in gs.app.status_md.content


def test_only_the_focused_vehicle_sends_the_tuning_series(gs):
    """The selected vehicle is asked for every stream, the others for their poses (50 Hz) and status only:
    vehicle 2 sends no ATTITUDE until it is selected, and vehicle 1 none once it is not."""
    def attitudes(sid):
        return len(gs.link.vehicles[sid].state.series["attitude"])

    def rates(seconds=1.0):
        before = {sid: (attitudes(sid), gs.link.vehicles[sid].state.pose_updates) for sid in (1, 2)}
        gs.run(seconds)
        return {sid: ((attitudes(sid) - a) / seconds, (gs.link.vehicles[sid].state.pose_updates - p) / seconds)
                for sid, (a, p) in before.items()}

    r = rates()
    assert r[1] == pytest.approx((25.0, 100.0), abs=3) and r[2] == pytest.approx((0.0, 100.0), abs=3)
    gs.app._select("vehicle 2")
    gs.run(0.5)  # the two vehicles' SET_MESSAGE_INTERVALs answered one at a time
    r = rates()
    assert r[2] == pytest.approx((25.0, 100.0), abs=3) and r[1] == pytest.approx((0.0, 100.0), abs=3)


def test_mission_preset_upload_download_and_active_item(gs):
    """The pentagon preset goes up with progress, comes back down identical, the vehicle flies it from
    'Start mission', and the drawn mission highlights the item MISSION_CURRENT names."""
    panel = gs.app.missions
    panel._set_plan(pentagon_plan())
    assert len(panel.plan) == 8 and "7: waypoint" in panel.select.options[6]
    panel._upload()
    gs.run_until(lambda: "uploaded" in panel.status.content, 5, "upload")
    assert [round(w.position[2], 3) for w in gs.vehicle().commander.mission if w.kind.name == "WAYPOINT"][-1] == 3.0
    planned = [w.position.copy() for w in panel.plan]
    panel._set_plan([])
    panel._download()
    gs.run_until(lambda: "downloaded" in panel.status.content, 5, "download")
    gs.app.refresh_panels()
    assert panel.progress.value == pytest.approx(100.0)
    np.testing.assert_allclose([w.position for w in panel.plan], planned, atol=1e-4)

    gs.app._arm()
    gs.run(1.0)
    gs.app._mode("MISSION")
    gs.run_until(lambda: gs.link.vehicles[1].state.mission_current >= 2, 60, "mission under way")
    gs.app.refresh_panels()
    points, active = gs.app.mission_views[1]._mission_shown
    assert len(points) == 8 and active == gs.link.vehicles[1].state.mission_current
    assert "mission" not in gs.app.command_md.content or "accepted" in gs.app.command_md.content


def test_plan_editing_add_move_delete(gs):
    panel = gs.app.missions
    panel._add()
    panel._add()
    assert [tuple(w.position) for w in panel.plan] == [(0.0, 0.0, 1.5), (0.5, 0.0, 1.5)]
    panel._moved_by_handle(1, np.array([1.0, 2.0, 2.5]))  # the 3D handle dragged
    assert tuple(panel.plan[1].position) == (1.0, 2.0, 2.5) and "(1.00, 2.00, 2.50)" in panel.select.options[1]
    panel.selected = 0
    panel._delete()
    assert len(panel.plan) == 1 and panel.selected == 0 and "| 1 | waypoint | 1.00 | 2.00 | 2.50 |" in panel.plan_md.content


def test_parameter_file_save_load_compare_and_apply(gs):
    """Download, then a file with two changed values: the comparison lists exactly those two, 'write'
    sets them on the vehicle (confirmed by its echo), and afterwards file and vehicle agree."""
    params = gs.app.parameters
    params._download()
    gs.run_until(lambda: gs.link.vehicles[1].params.progress == 1.0, 5, "parameters downloaded")
    v = gs.link.vehicles[1]
    values = {name: (p.value, p.param_type) for name, p in v.params.values.items()}
    text = format_qgc({**values, "WPT_RADIUS": (0.3, values["WPT_RADIUS"][1]),
                       "BS_FULL_MODEL": (0.0, values["BS_FULL_MODEL"][1])}, 1)
    params.file_a = ("changed.params", parse(text))
    params.show_comparison()
    assert "WPT_RADIUS" in params.compare_md.content and "BS_FULL_MODEL" in params.compare_md.content
    assert [name for name, _ in params._to_apply] == ["BS_FULL_MODEL", "WPT_RADIUS"]
    params._apply_file()
    gs.run(0.5)
    registry = gs.vehicle().vehicle.stack.params
    assert registry["WPT_RADIUS"] == pytest.approx(0.3) and registry["BS_FULL_MODEL"] == 0
    params.show_comparison()
    assert "no differences" in params.compare_md.content


def test_parameter_edit_out_of_range_is_not_sent(gs):
    params = gs.app.parameters
    params._download()
    gs.run_until(lambda: gs.link.vehicles[1].params.progress == 1.0, 5, "parameters downloaded")
    params.set("WPT_RADIUS", 1e6)
    assert "not sent" in params.status.content
    params.set("WPT_RADIUS", 0.25)
    gs.run(0.2)
    assert "confirmed" in params.status.content and gs.vehicle().vehicle.stack.params["WPT_RADIUS"] == 0.25


def triple_lag_metrics(tf: float) -> tuple[float, float]:
    """(10-90 % rise time, 5 % settling time) of 1 / (tf s + 1)^3, the prefilter (2.94) alone."""
    x = np.linspace(0.0, 20.0, 200001)
    y = 1.0 - np.exp(-x) * (1.0 + x + x * x / 2.0)
    return tf * (x[np.argmax(y >= 0.9)] - x[np.argmax(y >= 0.1)]), tf * x[np.argmax(y >= 0.95)]


@pytest.mark.parametrize("axis, size, tf_param, tf", [("z", 0.5, "REF_TF_POS", 0.5), ("yaw", 30.0, "REF_TF_YAW", 1.0)])
def test_step_test_measures_the_closed_loop(gs, axis, size, tf_param, tf):
    """Hovering, a 0.5 m climb or a 30 deg yaw step in OFFBOARD (the yaw prefilter tuned to 1 s first,
    from the page): the helper's rise and settling times are those of the reference prefilter
    1/(T_f s + 1)^3 within 15 % (the cascades track it closely; measured: z rise 2.01 s against 2.11 s,
    settling 3.29 against 3.15), with no overshoot to speak of; the vehicle ends in HOLD at the stepped
    point."""
    params = gs.app.parameters
    params._download()
    gs.run_until(lambda: gs.link.vehicles[1].params.progress == 1.0, 5, "parameters downloaded")
    params.set(tf_param, tf)
    gs.app._arm()
    gs.run(0.5)
    gs.app._takeoff()
    gs.run_until(lambda: gs.link.vehicles[1].state.mode == "HOLD" and gs.link.vehicles[1].state.landed == "in air",
                 20, "take-off done")
    gs.run(3.0)
    assert gs.vehicle().vehicle.stack.params[tf_param] == tf
    tuning = gs.app.tuning
    tuning.step_axis.value = axis
    tuning.step_size.value = size
    tuning.step_record.value = 10.0
    tuning.start_step_test()
    assert tuning.test is not None and tuning.test.active
    gs.run_until(lambda: not tuning.test.active, 15, "step test finished")
    m = tuning.test.metrics
    assert tuning.test.phase == "done" and m is not None, tuning.step_md.content
    rise, settling = triple_lag_metrics(tf)
    assert m.rise_time_s == pytest.approx(rise, rel=0.15), tuning.step_md.content
    assert m.settling_time_s == pytest.approx(settling, rel=0.15), tuning.step_md.content
    assert m.overshoot_pct < 3.0
    gs.run(1.0)
    state = gs.link.vehicles[1].state
    assert state.mode == "HOLD"
    if axis == "z":
        assert state.position[2] == pytest.approx(tuning.test.start_position[2] + 0.5, abs=0.05)
    else:
        assert math.degrees(state.attitude[2] - tuning.test.start_yaw) == pytest.approx(30.0, abs=2.0)
    assert "rise" in tuning.step_md.content


def test_logs_tab_lists_downloads_and_refuses_to_erase_while_armed(gs, tmp_path):
    """Two on-board logs on vehicle 1: the tab lists both, downloads the newest byte for byte into the data
    directory (over LOG_REQUEST_DATA / LOG_DATA, progress to 100 %), and will not erase while armed."""
    log_dir = tmp_path / "vehicle-logs"
    log_dir.mkdir()
    content = np.random.default_rng(3).bytes(150_000)
    (log_dir / "a-flight1.mcap").write_bytes(b"old")
    (log_dir / "b-flight2.mcap").write_bytes(content)
    gs.vehicle().endpoint.log_dir = log_dir
    gs.app.data_dir = tmp_path / "gcs"
    panel = gs.app.logs
    panel.download_dir = tmp_path / "gcs" / "downloads"
    panel.list()
    gs.run_until(lambda: len(panel.entries) == 2, 5, "logs listed")
    assert panel.select.value.startswith("2:") and "146.5 KiB" in panel.select.value
    panel.download()
    gs.run_until(lambda: "downloaded" in panel.status.content, 10, "download")
    gs.app.refresh_panels()
    assert panel.progress.value == pytest.approx(100.0)
    assert panel.last_file.read_bytes() == content and panel.last_file.is_relative_to(panel.download_dir)
    gs.app._arm()
    gs.run_until(lambda: gs.link.vehicles[1].state.armed, 5, "armed")
    panel._erase()
    assert "refused" in panel.status.content and len(list(log_dir.iterdir())) == 2

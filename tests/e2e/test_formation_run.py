"""A 5-vehicle formation change over MAVLink: `quadstack formation run` against `quadstack sitl --vehicles 5`.

The executor arms the vehicles, takes them off to their starts, streams the plan as OFFBOARD setpoints on the
vehicles' simulated time (the SITL runs at twice real time), lands them and prints one JSON line, judged on the
SITL's truth file too. The test waits for the executor's exit; the deadline only bounds a failure on a loaded
machine."""

import json
import subprocess
import sys

from sitl_helpers import MavSocket, free_udp_port, stop_process

RUN_DEADLINE_S = 900.0  # wall s: about 140 s of simulated flight at speed 2, and a planner to load


def test_five_vehicles_change_formation_over_mavlink(start_sitl, tmp_path):
    listener = MavSocket(("127.0.0.1", 9))  # the SITL's --gcs target, so that it sends nowhere else
    truth = tmp_path / "truth.jsonl"
    sitl = start_sitl(vehicles=5, speed=2.0, gcs_ports=[listener.address[1]], truth=truth)
    plan_file = tmp_path / "plan.json"
    cmd = [sys.executable, "-m", "quadstack.cli", "formation", "run", "--vehicles", "5", "--seed", "1",
           "--base-port", str(sitl.base_port), "--save-plan", str(plan_file), "--timeout", str(RUN_DEADLINE_S - 60),
           "--truth", str(truth)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=RUN_DEADLINE_S)
    finally:
        stop_process(proc)
        listener.close()
    result = json.loads(out.strip().splitlines()[-1])
    print(json.dumps(result))
    assert proc.returncode == 0, (result, err)
    assert result["phase"] == "done" and not result["aborted"] and result["finished"]
    assert len(result["arrival_error_m"]) == 5 and result["max_arrival_error_m"] <= 0.10
    plan = json.loads(plan_file.read_text())
    ds = plan["instance"]["ds"]
    assert result["min_estimated_distance_m"] >= ds - result["margin_m"]
    assert result["max_true_arrival_error_m"] <= 0.10 and result["bound_held"]
    assert result["true_min_distance_m"] >= ds - 2 * result["max_plan_deviation_m"]
    assert result["max_plan_deviation_m"] < 0.15  # the vehicles flew the plan, not near it
    assert plan["instance"]["v_max"] <= 0.76  # a speed the position loop tracks
    code, output = sitl.stop()
    assert code == 0, output


def test_a_plan_whose_starts_are_elsewhere_is_not_flown(start_sitl, tmp_path):
    """The thesis's scattered instance starts in the air, nowhere near the spawn grid: no vehicle is armed."""
    sitl = start_sitl(vehicles=3, speed=2.0, gcs_ports=[free_udp_port()])
    plan_file = tmp_path / "plan.json"
    subprocess.run([sys.executable, "-m", "quadstack.cli", "formation", "plan", "--vehicles", "3", "--seed", "2",
                    "--json", str(plan_file)], check=True, capture_output=True, timeout=600)
    proc = subprocess.run([sys.executable, "-m", "quadstack.cli", "formation", "run", "--plan", str(plan_file),
                           "--base-port", str(sitl.base_port), "--timeout", "600"],
                          capture_output=True, text=True, timeout=700)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 1 and result["aborted"], result
    assert "from below its start" in result["reason"]
    link = MavSocket(("127.0.0.1", sitl.vehicle_port(1)), heartbeat_period=1.0)
    try:
        hb = link.wait_type("HEARTBEAT", 60)
        assert hb is not None and not hb.base_mode & 128  # MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        link.close()
    code, output = sitl.stop()
    assert code == 0, output

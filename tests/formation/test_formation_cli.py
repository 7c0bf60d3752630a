"""`quadstack formation plan` on an instance file: the JSON line, the plan file, the figures, the refusal."""

import json

import numpy as np

from formation.instance import Instance, obstacle_instance
from formation.validate import validate
from quadstack.cli import build_parser, main


def test_plan_an_instance_file_and_check_its_plan(tmp_path, capsys):
    instance_file = tmp_path / "instance.json"
    instance_file.write_text(json.dumps(obstacle_instance(18, 2, 0).to_json()))
    plan_file, plots = tmp_path / "plan.json", tmp_path / "plots"
    assert main(["formation", "plan", "--instance", str(instance_file), "--json", str(plan_file),
                 "--plot", str(plots)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["safe"] and line["all_reached"] and line["min_distance_m"] >= 0.45
    assert {row["phase"] for row in line["steps"]} >= {"direct", "correction"}
    for key in ("adjacency_s", "clique_s", "clique_size", "duration_s"):
        assert all(key in row for row in line["steps"])
    plan = json.loads(plan_file.read_text())
    instance = Instance.from_json(plan["instance"])
    assert validate(instance, [np.array(p) for p in plan["paths"]], np.array(plan["assignment"])).ok
    names = sorted(p.name for p in plots.iterdir())
    assert len(names) == len(line["steps"]) + 1 and any(n.startswith("distances_vehicle_") for n in names)


def test_refusal_and_capt_exit_codes(capsys):
    assert main(["formation", "plan", "--vehicles", "18", "--malfunctioning", "2", "--no-virtual-targets"]) == 2
    assert "refused" in json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(["formation", "plan", "--vehicles", "18", "--malfunctioning", "2", "--planner", "capt"]) == 1
    assert main(["formation", "plan", "--vehicles", "25", "--seed", "2", "--planner", "capt"]) == 0


def test_bench_takes_a_list_of_sizes():
    assert build_parser().parse_args(["bench", "formation", "--vehicles", "25,50,100"]).vehicles == (25, 50, 100)
    assert build_parser().parse_args(["bench", "sim", "--vehicles", "4"]).vehicles == (4,)

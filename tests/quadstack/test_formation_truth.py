"""The SITL's truth file and a flight judged on it: written and read back, and the figures of a program
whose vehicles were exactly where the plan had them, or off it."""

import numpy as np
import pytest

from formation.executor import HOLD_AT_TARGETS_S, FormationExecutor
from quadstack.formation_truth import truth_metrics
from quadstack.sitl_truth import Truth, TruthRecorder

PATHS = [np.array([[0.0, -1.0, 0.0, 1.0], [4.0, 1.0, 0.0, 1.0]]),
         np.array([[0.0, 1.0, 0.0, 2.0], [4.0, -1.0, 0.0, 2.0]])]


def test_the_least_distance_covers_every_step_between_lines(tmp_path):
    recorder = TruthRecorder(tmp_path / "truth.jsonl", [1, 2], period_s=0.1)
    for k in range(25):  # 0.25 s at 100 Hz; the vehicles come within 0.5 m at one step only
        apart = 0.5 if k == 13 else 2.0
        recorder.record(k * 0.01, np.array([[0.0, 0.0, 1.0], [apart, 0.0, 1.0]]))
    recorder.close()
    (tmp_path / "truth.jsonl").open("a").write('{"t": 0.3, "posi')  # a line being written: left out
    truth = Truth.read(tmp_path / "truth.jsonl")
    assert truth.t == pytest.approx([0.0, 0.1, 0.2])
    assert truth.least == pytest.approx([2.0, 2.0, 0.5]) and truth.pairs.tolist() == [[1, 2]] * 3
    assert truth.positions.shape == (3, 2, 3)
    (tmp_path / "empty.jsonl").write_text("")
    with pytest.raises(ValueError):
        Truth.read(tmp_path / "empty.jsonl")


def _flown(executor: FormationExecutor, t0: float, offset=np.zeros(3)) -> Truth:
    """The truth of vehicles exactly on the program from vehicle time t0 (s), the second offset by `offset`."""
    t = np.arange(t0 - 1.0, t0 + executor.program.duration + 1.0, 0.1)
    positions = np.array([executor.program.all_planned(max(x - t0, 0.0)) for x in t])
    positions[:, 1] += offset
    least = np.linalg.norm(positions[:, 0] - positions[:, 1], axis=1)
    return Truth(t, positions, least, np.tile([1, 2], (len(t), 1)))


def test_a_flight_on_the_plan_and_one_off_it():
    ex = FormationExecutor(PATHS, [1, 2], ds=0.8)
    assert truth_metrics(ex, _flown(ex, 10.0)) == {}  # the program never ran
    ex.result.program_t0_s = 10.0
    on = truth_metrics(ex, _flown(ex, 10.0))
    assert on["max_plan_deviation_m"] == pytest.approx(0.0, abs=1e-9) and on["max_true_arrival_error_m"] < 1e-9
    assert on["true_min_distance_m"] == pytest.approx(1.0, abs=0.01)  # the swap passes 1 m apart in height
    # there at plan time 2 s, or back at 2 x 4 + 4 - 2 s
    assert min(abs(on["true_min_t_s"] - 2.0), abs(on["true_min_t_s"] - 10.0)) < 0.1 and on["bound_held"]
    off = truth_metrics(ex, _flown(ex, 10.0, np.array([0.0, 0.0, -0.3])))  # vehicle 2 flies 0.3 m low
    assert off["max_plan_deviation_m"] == pytest.approx(0.3, abs=1e-6)
    assert off["distance_bound_m"] == pytest.approx(0.2) and off["bound_held"]
    assert off["true_min_distance_m"] == pytest.approx(0.7, abs=0.01)
    assert off["true_arrival_error_m"] == pytest.approx([0.0, 0.3], abs=1e-6)
    assert ex.program.flight_time(ex.plan.makespan + HOLD_AT_TARGETS_S) < ex.program.duration

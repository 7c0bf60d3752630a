"""`quadstack compare controllers` and the hover yaw-step test (acceptance test E10's gates): the yaw coupling of
the mu controllers against backstepping, on the pentagon and at hover, and the command's rows, files and figures."""

import argparse
import json

import pytest

from quadstack import cli
from quadstack.commands.compare import seed_list
from quadstack.controller_comparison import CONTROLLERS, PENTAGON_METRICS, fly_controllers, summary_rows


@pytest.fixture(scope="module")
def rows() -> dict[str, dict]:
    """The rows of seed 1 in still air, by controller."""
    return {row["controller"]: row for row in summary_rows(fly_controllers([1], gusts=False), [1], False)}


def test_a_row_per_controller_with_median_and_worst_of_every_metric(rows):
    assert set(rows) == set(CONTROLLERS)
    for name, row in rows.items():
        assert row["pentagons_completed"] == 1, name
        for metric in PENTAGON_METRICS:
            assert row[metric]["median"] == row[metric]["worst"], (name, metric)  # one seed
        assert set(row["hover_yaw_step_max_m"]) == {"origin_tf_yaw_5s", "origin_tf_yaw_1s", "off_origin_tf_yaw_5s",
                                                    "off_origin_tf_yaw_1s"}


def test_the_mu_pentagon_drifts_more_at_the_corners_than_backstepping(rows):
    """E10: turning on the spot at the corners pushes the mu vehicle off farther than backstepping (seed 1:
    0.47 m against 0.04 m); rotating the states (MU_XY_FRAME = 1) brings its RMS below a fifth."""
    mu, bs, rotated = (rows[k]["yaw_turn_drift_max_m"]["worst"] for k in ("mu", "backstepping", "mu_xy_frame"))
    assert mu > 3.0 * bs
    assert rows["mu_xy_frame"]["yaw_turn_drift_rms_m"]["worst"] < 0.2 * rows["mu"]["yaw_turn_drift_rms_m"]["worst"]
    assert rotated < mu


def test_hover_yaw_step_off_the_origin_as_the_thesis_reports(rows):
    """E10 at (2, 0, 2): the mu vehicle moves farther with REF_TF_YAW 1 s than 5 s (seed 1: 1.07 m against
    0.35 m), MU_XY_FRAME = 1 takes it to its hover wander (2 cm), and backstepping stays within 5 cm."""
    step = {name: row["hover_yaw_step_max_m"] for name, row in rows.items()}
    mu, rotated, bs = step["mu"], step["mu_xy_frame"], step["backstepping"]
    assert mu["off_origin_tf_yaw_1s"]["worst"] > 2.0 * mu["off_origin_tf_yaw_5s"]["worst"]
    assert mu["off_origin_tf_yaw_5s"]["worst"] > 0.2
    for tf in ("5s", "1s"):
        assert rotated[f"off_origin_tf_yaw_{tf}"]["worst"] < 0.2 * mu[f"off_origin_tf_yaw_{tf}"]["worst"]
        assert rotated[f"off_origin_tf_yaw_{tf}"]["worst"] < 0.05
        assert bs[f"off_origin_tf_yaw_{tf}"]["worst"] < 0.05


def test_hover_yaw_step_at_the_origin_has_no_coupling(rows):
    """At the design note's (0, 0, 2) the heading frame rotates a zero position and reference: the mu vehicle
    moves no more than it wanders at hover plus 2 cm, whatever REF_TF_YAW (seed 1: 2.4 and 1.7 cm), against 35 cm
    2 m away."""
    mu = rows["mu"]
    for tf in ("5s", "1s"):
        assert mu["hover_yaw_step_max_m"][f"origin_tf_yaw_{tf}"]["worst"] < mu["hover_max_m"]["origin"]["worst"] + 0.02
    assert mu["hover_yaw_step_max_m"]["origin_tf_yaw_5s"]["worst"] < 0.2 * \
        mu["hover_yaw_step_max_m"]["off_origin_tf_yaw_5s"]["worst"]


@pytest.mark.parametrize("text, seeds", [("1-10", list(range(1, 11))), ("3", [3]), ("1,4,7", [1, 4, 7]),
                                         ("1-3,8,2", [1, 2, 3, 8])])
def test_seed_lists(text, seeds):
    assert seed_list(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-1", "1-", "-2", "1,,2"])
def test_bad_seed_lists_are_refused(text):
    with pytest.raises(argparse.ArgumentTypeError):
        seed_list(text)


def test_the_command_with_gusts_prints_rows_and_writes_json_and_figures(rows, tmp_path, capsys):
    """`compare controllers --seeds 1 --gusts --json F --plot DIR`: three JSON lines, the same in F, three PNG
    figures, exit status 0; the gusts move every controller off its still-air track."""
    status = cli.main(["compare", "controllers", "--seeds", "1", "--gusts", "--json", str(tmp_path / "rows.json"),
                       "--plot", str(tmp_path / "plots")])
    printed = capsys.readouterr().out.strip().splitlines()
    assert status == 0
    gusty = {row["controller"]: row for row in map(json.loads, printed)}
    assert (tmp_path / "rows.json").read_text().strip().splitlines() == printed
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "compare_corner_drift.png", "compare_paths_xy.png", "compare_torques.png"]
    assert all(row["gusts"] for row in gusty.values())
    for name in CONTROLLERS:
        assert gusty[name]["rms_cross_track_m"]["worst"] != rows[name]["rms_cross_track_m"]["worst"]
        assert gusty[name]["hover_yaw_step_max_m"] == rows[name]["hover_yaw_step_max_m"]  # still air

"""`quadstack design mu`: a fresh z design through the command reproduces the shipped data (E6)."""

import json

import pytest

pytest.importorskip("control")
pytest.importorskip("slycot")

from flightstack.control.mu import SHIPPED, load_controllers  # noqa: E402
from quadstack.cli import main  # noqa: E402


def test_design_mu_z_reproduces_the_shipped_controller(tmp_path, capsys):
    """One JSON line on stdout, progress on stderr, a data file the runtime loads; gamma, mu and orders within
    2 % of the shipped ones."""
    out = tmp_path / "mu.json"
    assert main(["design", "mu", "--channel", "z", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert "z: D-K 1" in captured.err
    shipped = json.loads(SHIPPED.read_text())["channels"]["z"]
    for key in ("gamma", "mu", "mu_complex", "mu_reduced", "mu_reduced_complex"):
        assert summary[key] == pytest.approx(shipped[key], rel=0.02), key
    assert (summary["order_full"], summary["order_reduced"]) == (shipped["order_full"], shipped["order_reduced"]) \
        == (16, 5)
    assert summary["seconds"] > 0
    assert list(load_controllers(out)) == ["z"]


def test_design_mu_refuses_an_unknown_channel(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["design", "mu", "--channel", "w"])
    assert stop.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_design_mu_refuses_an_output_in_a_missing_directory(tmp_path, capsys):
    """Before any design work: one line on stderr, exit status 2."""
    assert main(["design", "mu", "--channel", "z", "--out", str(tmp_path / "missing" / "mu.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such directory" in err

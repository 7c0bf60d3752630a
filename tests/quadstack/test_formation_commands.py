"""`quadstack fly formation` and `quadstack formation run`: bad arguments and inputs are one stderr line and exit
status 2, before anything flies."""

import pytest

from quadstack.cli import main


def test_a_malformed_vehicle_address_is_an_argument_error(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["formation", "run", "--vehicles", "3", "--connect", "1=udp:127.0.0.1:x"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.splitlines()) == 1 and "--connect" in err


@pytest.mark.parametrize("argv, says", [
    (["formation", "run", "--plan", "/nonexistent/plan.json"], "No such file"),
    (["formation", "run", "--vehicles", "3", "--connect", "1=udp:127.0.0.1:14601",
      "--connect", "2=udp:127.0.0.1:14602"], "2 --connect addresses for a plan of 3 vehicles"),
    (["formation", "run", "--vehicles", "3", "--base-port", "65534"], "1..65535"),
    (["formation", "run", "--vehicles", "3", "--margin", "0.9"], "margin"),
    (["fly", "formation", "--vehicles", "0"], "--vehicles"),
    (["fly", "formation", "--clearance", "-1"], "--clearance"),
    (["fly", "formation", "--param", "REF_TF_POS=0.3"], "pentagon"),
])
def test_bad_inputs_are_one_line_and_exit_2(capsys, argv, says):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and says in err, err


def test_an_instance_that_does_not_fit_the_room_is_refused(capsys):
    assert main(["fly", "formation", "--vehicles", "25", "--ds", "1.0"]) == 2
    out = capsys.readouterr().out
    assert '"refused"' in out and "could not place 25 targets" in out

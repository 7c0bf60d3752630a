"""The pentagon flight's figures are written as non-trivial PNG files."""

from quadstack.pentagon import fly_pentagon
from quadstack.plots import write_plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NAMES = ["path_3d.png", "position_yaw.png", "torques.png", "lift.png", "estimate_position.png",
         "estimate_attitude.png", "estimate_biases.png", "motors.png"]


def test_write_plots(tmp_path):
    out = tmp_path / "plots"
    paths = write_plots(fly_pentagon(1), out)
    assert [p.name for p in paths] == NAMES
    for p in paths:
        assert p.parent == out and p.is_file(), p
        data = p.read_bytes()
        assert data[:8] == PNG_SIGNATURE, p
        assert len(data) > 10_000, (p, len(data))

"""A run is a pure function of its seed: the same seed gives the same JSON, bit for bit."""

import json
import subprocess
import sys

import pytest

WALL_FIELDS = {"wall_seconds", "realtime_factor"}


def _fly(seed: int) -> dict:
    out = subprocess.run([sys.executable, "-m", "quadstack.cli", "fly", "pentagon", "--seed", str(seed)],
                         capture_output=True, text=True, check=True).stdout
    return {k: v for k, v in json.loads(out.strip().splitlines()[-1]).items() if k not in WALL_FIELDS}


@pytest.mark.e2e
def test_same_seed_same_json_in_separate_processes():
    """Two processes, seed 4: every field except wall time is identical (floats compared exactly);
    seed 5 differs, so the comparison can fail."""
    first, second, other = _fly(4), _fly(4), _fly(5)
    assert first == second
    assert first["est_pos_rms_m"] != other["est_pos_rms_m"]

"""`--gusts [--gust-seed S]` of `quadstack sitl` and `quadstack fly pentagon`: S is the --seed unless given, and
--gust-seed alone implies --gusts; each SITL vehicle flies in gusts of its own, vehicle K's of [S, K]; without the
options, still air."""

import numpy as np
import pytest

from quadstack.bench.harness import free_base_port
from quadstack.cli import build_parser
from quadstack.commands.arguments import gust_seed
from quadstack.sitl import Sitl
from sim.gusts import HOLD_NS, Gusts

TIMES_NS = [k * 37 * HOLD_NS for k in range(50)]


OPTIONS = [([], None), (["--gusts"], 1), (["--gusts", "--seed", "4"], 4), (["--gust-seed", "9"], 9),
           (["--gusts", "--seed", "4", "--gust-seed", "9"], 9)]


@pytest.mark.parametrize("argv, seed", OPTIONS)
def test_fly_pentagon_options(argv, seed):
    assert gust_seed(build_parser().parse_args(["fly", "pentagon", *argv])) == seed


@pytest.mark.parametrize("argv, seed", OPTIONS)
def test_sitl_vehicles_fly_in_their_own_gusts(argv, seed, tmp_path):
    sitl = Sitl(2, speed=0.0, gcs=[], base_port=free_base_port(2), data_dir=tmp_path, gust_seed=gust_seed(build_parser().parse_args(["sitl", *argv])))
    try:
        for v in sitl.vehicles:
            gusts = v.vehicle.world.gusts
            if seed is None:
                assert gusts is None
                continue
            expected = Gusts([seed, v.system_id])
            np.testing.assert_array_equal([gusts.at(t) for t in TIMES_NS], [expected.at(t) for t in TIMES_NS])
        if seed is not None:
            first, second = (v.vehicle.world.gusts for v in sitl.vehicles)
            assert not np.array_equal(first.at(0), second.at(0))
    finally:
        sitl.close()

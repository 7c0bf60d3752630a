"""The headless formation flight (`quadstack fly formation`): ten vehicles through a planned change, and the
near-collision report on the console and in the flight logs."""

import json

import numpy as np
import pytest

from formation.figures import flown_distance_figure, write_flown_distance_figure
from formation.setpoints import HOLD_AT_TARGETS_S
from logs.reader import FlightLog
from quadstack.fleet_flight import ARRIVAL_TOLERANCE_M, Fleet, fly_formation
from quadstack.formation_instance import DEMO_DS, room_instance
from sim import dynamics


def test_ten_vehicles_fly_a_planned_change(tmp_path):
    instance = room_instance(10, 1)
    flight = fly_formation(instance, 1)
    m = flight.metrics()
    print(json.dumps(m))
    assert m["ds_m"] == DEMO_DS and m["took_off"] and m["landed"]
    assert len(m["arrival_error_m"]) == 10 and max(flight.arrival_error_m) <= ARRIVAL_TOLERANCE_M
    assert flight.min_distance_m >= instance.ds - 2 * flight.max_deviation_m
    assert flight.max_deviation_m < 0.15  # the vehicles flew the plan, not near it
    assert m["near_collisions"] == 0
    assert flight.flight_min_distance_m <= flight.min_distance_m
    assert 0 < m["min_distance_pair"][0] < m["min_distance_pair"][1] <= 10
    # Fig. 4.18 flown: the least true distance per step over the program, there and (mirrored) back
    flown = np.array(flight.flown)
    assert flown[:, 1].min() >= flight.min_distance_m and flown[-1, 0] == pytest.approx(
        2 * flight.plan.makespan + HOLD_AT_TARGETS_S)
    figure = flown_distance_figure(flight.plan, flown, HOLD_AT_TARGETS_S, "true")
    planned, there, back = (line.get_xydata() for line in figure.axes[0].lines[:3])
    assert np.all(back[:, 0] >= -1e-9) and np.all(back[:, 0] <= flight.plan.makespan + 1e-9)
    assert there[:, 1].min() >= instance.ds - 2 * flight.max_deviation_m
    assert planned[:, 1].min() == pytest.approx(flight.plan.validation.min_distance_m, abs=0.01)
    assert write_flown_distance_figure(flight.plan, flown, HOLD_AT_TARGETS_S, "true", tmp_path).stat().st_size > 1000


def test_a_near_collision_is_reported_on_the_console_and_in_both_logs(tmp_path, capsys):
    fleet = Fleet(3, seed=2, clearance=0.05, log_dir=tmp_path)
    for _ in range(3):
        fleet.step()
    state = fleet.vehicles[1].world.state
    state[dynamics.POS][0] = fleet.vehicles[0].world.state[0] + 0.6  # standing 0.6 m apart: the rotors overlap
    for _ in range(3):
        fleet.step()
    fleet.close()
    assert len(fleet.near_collisions) == 1
    event = fleet.near_collisions[0]
    assert (event.i, event.j) == (0, 1) and event.distance_m == 0.0
    assert "near-collision: rotor discs of vehicles 1 and 2" in capsys.readouterr().err
    for k, expected in ((1, True), (2, True), (3, False)):
        log = FlightLog(tmp_path / f"vehicle-{k}.mcap")
        texts = [e.text for e in log.events() if e.kind == "log"]
        assert any("near-collision" in t and "vehicles 1 and 2" in t for t in texts) is expected, (k, texts)
    assert np.isfinite(fleet.positions()).all()

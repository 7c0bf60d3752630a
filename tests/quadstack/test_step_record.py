"""The step record (quadstack/step_record.py): every field declared with its size, unit and frame; the
vehicle's arrays fill its gathered columns at their boundaries; the in-memory record of a flight is the log's
rows."""

import numpy as np

from logs.step_schema import columns_of, holes
from quadstack.lockstep import LockstepVehicle
from quadstack.recorder import FlightRecord
from quadstack.step_record import DERIVED, STEP_RECORD, TOPICS, gathered_views

SPATIAL_FRAMES = {"K_E", "K_h", "K_s"}


def test_every_field_has_a_size_a_unit_and_a_frame():
    columns = [*STEP_RECORD.row_columns, *DERIVED]
    assert len({c.name for c in columns}) == len(columns)
    for c in columns:
        assert c.size >= 1 and c.unit and c.doc, c.name
        assert isinstance(c.frame, str), c.name
        if c.size == 3 and c.unit not in ("1",):  # a vector quantity says in which frame
            assert c.frame in SPATIAL_FRAMES, c.name
    assert STEP_RECORD.row_size == sum(c.size for c in STEP_RECORD.row_columns)


def test_every_column_is_logged_or_derived_from():
    """No column is copied each step for nothing (sampled topics' `when` columns are their times)."""
    named = {name for topic in TOPICS for message in topic.messages for hole in holes(message)
             if hasattr(hole, "column") for name in columns_of(hole)} | {t.when for t in TOPICS if t.when}
    derived_from = {"time_ns", "truth_quaternion", "estimate_attitude", "target", "reference", "control_lift",
                    "control_torque", "control_attitude_ref", "rotor_speed_ref"}
    unused = {c.name for c in STEP_RECORD.row_columns} - named - derived_from
    # active_waypoint and control_clips are for the metrics; control_volts comes with FlightStack.out's view (the
    # volts applied are logged)
    assert unused == {"active_waypoint", "control_clips", "control_volts"}


def test_the_vehicle_arrays_fill_the_gathered_columns_at_their_boundaries():
    vehicle = LockstepVehicle(np.random.SeedSequence(1))
    boundaries = {STEP_RECORD.row.start(c.name) for c in STEP_RECORD.gathered} | {STEP_RECORD.gathered_span.stop}
    for steps in (0, 3):  # before the estimator starts (NaN stands in for it), and after
        for _ in range(steps):
            vehicle.step()
        at = STEP_RECORD.gathered_span.start
        for view in gathered_views(vehicle):
            assert at in boundaries
            at += view.size
        assert at == STEP_RECORD.gathered_span.stop


def test_the_in_memory_record_is_the_vehicle_state_of_each_step():
    vehicle = LockstepVehicle(np.random.SeedSequence(2))
    record = FlightRecord()
    truth, estimates = [], []
    for _ in range(40):
        vehicle.step()
        record.sample(vehicle)
        truth.append(vehicle.world.state.copy())
        estimate = vehicle.stack.estimate
        estimates.append(np.full(3, np.nan) if estimate is None else estimate.position)
    r = record.arrays()
    assert np.array_equal(r["true_pos"], np.array(truth)[:, 0:3])
    assert np.array_equal(r["est_pos"], np.array(estimates), equal_nan=True)
    assert np.isnan(r["est_pos"][0]).all() and np.isfinite(r["est_pos"][-1]).all()
    assert len(r["meas_time"]) == 20 and np.array_equal(r["meas_true_pos"], r["true_pos"][1::2])

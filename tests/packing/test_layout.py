"""packing/layout.py: fields tile the buffer without gaps or overlaps, views and packs agree, and a bad layout
fails when it is declared (at import time of the module declaring it); every kernel layout of the flight
loop is checked the same way."""

import importlib

import numpy as np
import pytest

from packing.layout import Layout, LayoutError


def test_fields_tile_the_buffer_in_order_without_overlap():
    layout = Layout([("a", 3), ("m", (2, 3)), ("s", 1)], size=10)
    covered = np.zeros(layout.size, int)
    for name in layout:
        covered[layout[name]] += 1
    assert covered.tolist() == [1] * 10
    assert [layout.start(n) for n in layout] == [0, 3, 9] and layout.count("m") == 6
    assert layout.span("m", "s") == slice(3, 10)


def test_views_and_pack_use_the_declared_shapes():
    layout = Layout([("v", 2), ("m", (2, 2))])
    packed = layout.pack(v=[1.0, 2.0], m=np.array([[3.0, 4.0], [5.0, 6.0]]))
    assert packed.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    views = layout.views(packed)
    assert views["m"].shape == (2, 2) and views["m"][1, 0] == 5.0
    views["v"][0] = 9.0
    assert packed[0] == 9.0  # a view, not a copy
    rows = np.arange(12.0).reshape(2, 6)
    assert layout.view(rows, "m").shape == (2, 2, 2)


@pytest.mark.parametrize("fields, size, message", [
    ([("a", 3), ("a", 1)], None, "declared twice"),
    ([("a", 0)], None, "no elements"),
    ([("a", (2, 0))], None, "no elements"),
    ([("a", 3), ("b", 2)], 6, "5 elements, 6 expected"),
])
def test_a_bad_layout_is_refused_when_declared(fields, size, message):
    with pytest.raises(LayoutError, match=message):
        Layout(fields, size=size)


def test_pack_refuses_missing_fields_and_views_a_wrong_size():
    layout = Layout([("a", 1), ("b", 2)])
    with pytest.raises(LayoutError, match="missing or unknown"):
        layout.pack(a=1.0)
    with pytest.raises(LayoutError, match="2 elements for a layout of 3"):
        layout.views(np.zeros(2))
    with pytest.raises(LayoutError, match="declared after"):
        layout.span("b", "a")


def test_a_module_with_a_bad_layout_fails_at_import(tmp_path, monkeypatch):
    """The import-time assertion fires: a module whose layout disagrees with its expected size cannot be
    imported."""
    (tmp_path / "bad_kernel.py").write_text(
        "from packing.layout import Layout\nSTATE = Layout([('position', 3), ('quaternion', 4)], size=6)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(LayoutError, match="the fields take 7 elements, 6 expected"):
        importlib.import_module("bad_kernel")


def test_the_flight_loop_layouts_match_the_arrays_their_kernels_use():
    from flightstack.control.backstepping import MEMORY, ControlMemory
    from flightstack.estimation import estimator
    from flightstack.onboard import CONFIG, OUT, FlightStack
    from sim import dynamics, fleet, world

    stack = FlightStack()
    assert stack.out.size == OUT.size and stack._packed_control.size == CONFIG.size
    assert ControlMemory().buffer.size == MEMORY.size
    assert tuple(estimator.STATE) == estimator.EstimatorState._fields[1:]
    assert stack.estimator.inputs.size == estimator.INPUTS.size
    assert stack.estimator._packed.size == estimator.CONFIG.size
    w = world.World(1)
    assert w.state.size == dynamics.STATE.size and w.fleet.floats.shape[1] == fleet.ROW.size
    assert w.fleet.floats[w.row, fleet.ROW["consts"]].size == fleet.CONSTS.size
    assert w.samples.size == fleet.SAMPLES.size and w.fleet.schedule.shape[1] == fleet.SCHEDULE.size
    assert w.fleet.blocks.shape[1] == fleet.BLOCKS.size

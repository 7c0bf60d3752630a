"""The live fleet's scene nodes on a real viser server (no browser): rows in ascending system id, one update
per node and frame, a vehicle hidden until its first pose, labels that follow only vehicles that moved, the
scale control, setpoints shown and hidden, and one trail node for the whole fleet."""

import socket

import numpy as np
import pytest
import viser

from groundstation import fleet_view as fv
from groundstation.scene import TRAIL_POINTS, TRAIL_REDRAW_S

LEVEL = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture
def server():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    yield server
    server.stop()


def _closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Every edge of the mesh is shared by exactly two faces, in opposite directions (closed, consistently
    oriented), and the signed volume is positive (faces point outward)."""
    edges = {}
    for f in faces:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            edges[(a, b)] = edges.get((a, b), 0) + 1
    volume = np.einsum("ij,ij->i", vertices[faces[:, 0]], np.cross(vertices[faces[:, 1]], vertices[faces[:, 2]]))
    return all(n == 1 and edges.get((b, a)) == 1 for (a, b), n in edges.items()) and volume.sum() > 0


def test_the_meshes_are_closed_and_outward():
    assert _closed(*fv.box((0.3, 0.2, 0.1), (1.0, 0.0, 0.0)))
    assert _closed(*fv.cylinder(0.11, 0.012, (0.23, 0.0, 0.03)))
    assert _closed(*fv.sphere(0.04))
    v, f = fv.merged(fv.box((1, 1, 1)), fv.box((1, 1, 1), (3, 0, 0)))
    assert len(v) == 16 and f.max() == 15 and _closed(v, f)
    assert np.ptp(fv.ARMS[0, :, 0]) == pytest.approx(0.46)  # motor axes 0.23 m from the centre


def test_rows_are_ascending_ids_and_a_vehicle_is_hidden_until_its_first_pose(server):
    fleet = fv.FleetView(server.scene, scale=2.5)
    for sid in (3, 1, 2):
        fleet.add(sid)
    fleet.set_pose(3, (1.0, 2.0, 0.5), LEVEL)
    fleet.set_pose(1, (np.nan, 0.0, 0.0), LEVEL)  # no estimate yet: ignored
    fleet.draw(0.0)
    assert not fleet._nodes  # made once no vehicle appeared for ADD_SETTLE_S
    fleet.draw(fv.ADD_SETTLE_S)
    assert fleet.system_ids == [1, 2, 3]
    hull = fleet._nodes[fv.HULL_NODE]
    np.testing.assert_allclose(hull.batched_positions[2], (1.0, 2.0, 0.5))
    np.testing.assert_allclose(hull.batched_scales, (0.0, 0.0, 2.5))  # 1 and 2 not drawn
    for name in (fv.ROTORS_NODE, fv.NOSE_NODE):
        np.testing.assert_array_equal(fleet._nodes[name].batched_positions, hull.batched_positions)
    assert fleet.moved(1, (0.0, 0.0, 0.0), LEVEL, 0.005, 0.5)  # nothing drawn: anything is a move
    assert not fleet.moved(3, (1.001, 2.0, 0.5), LEVEL, 0.005, 0.5)
    assert fleet.moved(3, (1.0, 2.0, 0.5), (np.cos(0.01), 0.0, 0.0, np.sin(0.01)), 0.005, 0.5)  # 1.15 deg

    fleet.set_scale(1.0)
    fleet.set_pose(1, (0.0, 0.0, 0.1), LEVEL)
    fleet.draw(0.1)
    np.testing.assert_allclose(hull.batched_scales, (1.0, 0.0, 1.0))
    fleet.add(4)  # a new vehicle: the nodes are made again with a row more
    fleet.draw(1.0)
    fleet.draw(1.0 + fv.ADD_SETTLE_S)
    assert fleet._nodes[fv.HULL_NODE] is not hull and fleet._nodes[fv.HULL_NODE].batched_positions.shape == (4, 3)


def test_a_frame_sends_one_update_per_node_for_the_whole_fleet(server):
    fleet = fv.FleetView(server.scene)
    for sid in range(1, 26):
        fleet.add(sid)
        fleet.set_pose(sid, (0.1 * sid, 0.0, 1.0), LEVEL)
    fleet.draw(0.0)
    fleet.draw(fv.ADD_SETTLE_S)
    sent = []
    queue = server.scene._websock_interface.queue_message
    server.scene._websock_interface.queue_message = lambda m: (sent.append(m), queue(m))
    for sid in range(1, 26):
        fleet.set_pose(sid, (0.1 * sid, 0.05, 1.0), (np.cos(0.1), 0.0, 0.0, np.sin(0.1)))
    fleet.draw(0.01)  # labels were placed at 0.0: not again before 1 / fv.LABEL_HZ
    updates = sorted((m.name, tuple(m.updates)) for m in sent)
    assert updates == sorted([(name, (prop,)) for name in (fv.HULL_NODE, fv.ROTORS_NODE, fv.NOSE_NODE)
                              for prop in ("batched_positions", "batched_wxyzs")] + [(fv.ARMS_NODE, ("points",))])
    arms = fleet._nodes[fv.ARMS_NODE].points.reshape(25, 2, 2, 3)  # turned 2 * 0.1 rad about z, at 1x
    a = 0.2
    np.testing.assert_allclose(arms[0, 0, 1], (0.1 + 0.23 * np.cos(a), 0.05 + 0.23 * np.sin(a), 1.0), atol=1e-6)
    np.testing.assert_allclose(arms[0, 1, 1], (0.1 - 0.23 * np.sin(a), 0.05 + 0.23 * np.cos(a), 1.0), atol=1e-6)


def test_labels_follow_vehicles_that_moved_at_most_label_hz(server):
    fleet = fv.FleetView(server.scene)
    fleet.add(1)
    fleet.add(2)
    fleet.set_pose(1, (0.0, 0.0, 1.0), LEVEL)
    fleet.set_pose(2, (1.0, 0.0, 1.0), LEVEL)
    fleet.draw(-1.0)
    fleet.draw(0.0)
    anchors = fleet._anchors
    assert anchors[1].visible and tuple(anchors[2].position) == (1.0, 0.0, 1.0)
    fleet.set_pose(1, (0.5, 0.0, 1.0), LEVEL)
    fleet.set_pose(2, (1.0 + fv.LABEL_STILL_M / 2, 0.0, 1.0), LEVEL)  # jitter: its label stays
    fleet.set_label(1, "#1 OFFBOARD armed")
    fleet.draw(0.5 / fv.LABEL_HZ)
    assert tuple(anchors[1].position) == (0.0, 0.0, 1.0)  # not yet
    fleet.draw(1.0 / fv.LABEL_HZ)
    assert tuple(anchors[1].position) == (0.5, 0.0, 1.0) and fleet._label_handles[1].text == "#1 OFFBOARD armed"
    assert tuple(anchors[2].position) == (1.0, 0.0, 1.0)


def test_setpoints_and_one_trail_node_for_the_fleet(server):
    fleet = fv.FleetView(server.scene)
    fleet.add(1)
    fleet.add(2)
    fleet.show_setpoint(2, (0.0, 1.0, 1.5))
    fleet.draw(-1.0)
    fleet.draw(0.0)
    setpoints = fleet._nodes[fv.SETPOINTS_NODE]
    np.testing.assert_allclose(setpoints.batched_scales, (0.0, 1.0))
    np.testing.assert_allclose(setpoints.batched_positions[1], (0.0, 1.0, 1.5))
    fleet.show_setpoint(2, None)
    fleet.draw(0.01)
    np.testing.assert_allclose(setpoints.batched_scales, (0.0, 0.0))

    t = 0.0
    for k in range(TRAIL_POINTS + 50):
        t += TRAIL_REDRAW_S / 4
        fleet.set_pose(1, (2 * fv.TRAIL_STEP_M * k, 0.0, 1.0), LEVEL)
        fleet.set_pose(2, (0.0, 0.0, 1.0 + fv.TRAIL_STEP_M / 2 * k), LEVEL)  # under a step each time: fewer points
        fleet.draw(t)
    assert len(fleet.trails[1]) == TRAIL_POINTS and fleet.trails[1][-1][0] == pytest.approx(2 * fv.TRAIL_STEP_M * 349)
    assert 0.4 * (TRAIL_POINTS + 50) < len(fleet.trails[2]) < 0.6 * (TRAIL_POINTS + 50)
    trails = fleet._nodes[fv.TRAILS_NODE]
    assert [h for h in server.scene._handle_from_node_name.values() if h.name == fv.TRAILS_NODE] == [trails]
    blocks = np.asarray(trails.points, float).reshape(2, TRAIL_POINTS, 3)  # a block per vehicle, newest last
    np.testing.assert_allclose(blocks[0], fleet.trails[1], rtol=1e-3, atol=2e-3)  # float16 on the wire
    short = len(fleet.trails[2])  # vehicle 2's trail; the rest of its block repeats its oldest point
    np.testing.assert_allclose(blocks[1, -short:], fleet.trails[2], rtol=1e-3, atol=2e-3)
    np.testing.assert_allclose(blocks[1, :-short], np.broadcast_to(blocks[1, -short], blocks[1, :-short].shape))
    colors = trails.colors.reshape(2, TRAIL_POINTS, 3)
    assert (colors[0, 0] > colors[0, -1]).all()  # the oldest faded towards white

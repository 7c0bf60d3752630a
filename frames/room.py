"""The default room in K_E (ENU, origin on the floor at the room's centre): a 6 m x 6 m floor, 4 m high, and
the positioning system's sensor units at its upper corners pointing at its centre. The world (sim/), the
positioning system, the geofence and the ground station's scene take the room from here."""

import numpy as np

SIZE_M = (6.0, 6.0, 4.0)  # m: x (east) and y (north) extent of the floor, height of the ceiling
#: m, K_E: (low, high) of x, y, z
BOUNDS_M = ((-SIZE_M[0] / 2, SIZE_M[0] / 2), (-SIZE_M[1] / 2, SIZE_M[1] / 2), (0.0, SIZE_M[2]))
CENTRE_M = (0.0, 0.0, SIZE_M[2] / 2)  # m, K_E: what the corner units point at
UNIT_INSET_M = 0.1  # m: the corner units' distance from the walls and from the ceiling
#: The corner units in order: the signs of their x and y.
CORNERS = ((1, 1), (-1, 1), (-1, -1), (1, -1))


def look_at_rotation(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """R (K_E -> camera) whose camera +z points from `position` to `target` (K_E, m), image rows (+y) pointing
    as far down as possible (so the picture is upright). Looking straight along `up`, a fixed +x is chosen."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))  # right, seen along z with up above
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(z, x), z])


def unit_poses(size=SIZE_M, inset: float = UNIT_INSET_M, ceiling_unit: bool = False) -> list[tuple]:
    """(c, R) of each sensor unit of a room of `size` (m): its pinhole in K_E (m) and R (K_E -> camera). Four
    at the upper corners (in CORNERS' order), `inset` (m) from the walls and the ceiling, pointing at the
    room's centre; with `ceiling_unit` a fifth at the middle of the ceiling, pointing down."""
    w, d, h = size
    target = np.array([0.0, 0.0, h / 2])
    centres = [np.array([sx * (w / 2 - inset), sy * (d / 2 - inset), h - inset]) for sx, sy in CORNERS]
    poses = [(c, look_at_rotation(c, target)) for c in centres]
    if ceiling_unit:
        c = np.array([0.0, 0.0, h - inset])
        poses.append((c, look_at_rotation(c, [0.0, 0.0, 0.0])))
    return poses

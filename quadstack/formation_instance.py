"""The formation change flown in the room: starts above the SITL's spawn grid, targets spread through the room.

The thesis's first example spreads its starts through a box of side 1.5 c ds sqrt(N) (5.1 m at N = 25 and
ds = 0.45 m) with no floor to take off from. Flown, the vehicles stand on the SITL's spawn grid (1 m apart,
quadstack/sitl.py), climb straight up to their starts, fly the plan, fly it back (the reverse of a safe plan is
safe: time reversal keeps every pairwise distance) and land straight down, so:
- vehicle k's start is above its spawn point, at one of two heights in a checkerboard, DZ apart (plus a
  seeded jitter): neighbours 1 m apart on the grid are then more than c ds apart in 3D, as (4.10) needs;
- the targets are seeded uniform points of the room's flight box (TARGET_LOW..TARGET_HIGH: the geofence
  with the rotors' reach inside it) more than c ds apart in 3D.
Positions in K_E (m, z up, origin on the floor at the room's centre); vehicle k is system id k + 1.
"""

import math

import numpy as np

from formation.distance import PREMISE_C
from formation.instance import Instance
from quadstack.sitl import SPAWN_SPACING, spawn_positions

#: Safety distance (m) of the demo: the rotor discs of two vehicles whose centres are ds apart stay more
#: than 0.12 m apart (2 x 0.34 m is the closest two "+" frames of 0.23 m arms and 0.11 m rotors can come).
#: The thesis's 0.45 m (formation.instance.THESIS_DS) lets rotors touch; `--ds 0.45` flies it.
DEMO_DS = 0.8
#: Speed limit of the flown plans (m/s): the position loop tracks it; it saturates near 0.76 m/s.
FLIGHT_V_MAX = 0.5
START_HEIGHT = 1.0  # m: the lower checkerboard layer of starts
START_JITTER = 0.05  # m: each start's height varies by up to this, seeded
TARGET_LOW = np.array([-2.3, -2.3, 1.2])  # m: geofence (2.7 m, 3.7 m) less the rotors' reach and 0.06 m
TARGET_HIGH = np.array([2.3, 2.3, 3.2])
PREMISE_MARGIN = 0.02  # m added to c ds in the placement


def layer_step(ds: float, c: float = PREMISE_C) -> float:
    """Height (m) between the two start layers: 1 m grid neighbours are c ds + margin apart at the least."""
    need = c * ds + PREMISE_MARGIN + 2 * START_JITTER
    return math.sqrt(max(need * need - SPAWN_SPACING * SPAWN_SPACING, 0.0)) + 2 * START_JITTER


def room_instance(vehicles: int, seed: int, ds: float = DEMO_DS, v_max: float = FLIGHT_V_MAX) -> Instance:
    """The seeded instance flown by `quadstack fly formation` and `quadstack formation run --vehicles N`."""
    rng = np.random.default_rng(seed)
    spawn = np.array(spawn_positions(vehicles))
    cols = math.ceil(math.sqrt(vehicles))
    layer = np.array([(k % cols + k // cols) % 2 for k in range(vehicles)])
    heights = START_HEIGHT + layer * layer_step(ds) + rng.uniform(-START_JITTER, START_JITTER, vehicles)
    starts = np.column_stack([spawn, heights])
    spacing = PREMISE_C * ds + PREMISE_MARGIN
    targets = np.empty((0, 3))
    for _ in range(20000 * vehicles):
        if len(targets) == vehicles:
            break
        p = rng.uniform(TARGET_LOW, TARGET_HIGH)
        if len(targets) == 0 or np.min(np.linalg.norm(targets - p, axis=1)) > spacing:
            targets = np.vstack([targets, p])
    if len(targets) < vehicles:
        raise ValueError(f"could not place {vehicles} targets {spacing:.2f} m apart in the room")
    instance = Instance(starts=starts, targets=targets, ds=ds, v_max=v_max)
    violation = instance.premise_violation()
    if violation:
        raise ValueError(violation[0])
    return instance

"""Near-collisions between simulated vehicles: the distance between their rotor discs.

Each vehicle carries four rotor discs of radius ROTOR_RADIUS in its body x-y plane, centred on the "+" arms
at (+-l, 0, 0) and (0, +-l, 0) (l = QuadrotorParams.arm, 0.23 m). Two discs that do not intersect have a
closest pair of points of which at least one lies on a rim, so the distance between discs A and B is the
least of rim(A) to disc(B) and rim(B) to disc(A); rims are sampled at RIM_POINTS points, which overestimates
the distance by at most r (1 - cos(pi / RIM_POINTS)), 0.24 mm. Positions in K_E (m, z up).
"""

import math
from dataclasses import dataclass

import numpy as np

from frames.rotations import rot_from_quat
from sim.dynamics import POS, QUAT
from sim.vehicle_model import QuadrotorParams

#: Radius of a rotor disc (m): a 9-inch propeller, as the ground station draws it. Not in QuadrotorParams,
#: which holds what the dynamics use.
ROTOR_RADIUS = 0.11
RIM_POINTS = 48
_ANGLES = np.linspace(0.0, 2.0 * math.pi, RIM_POINTS, endpoint=False)
_RIM = np.stack([np.cos(_ANGLES), np.sin(_ANGLES), np.zeros(RIM_POINTS)], axis=1)  # unit rim, disc frame


@dataclass(frozen=True)
class NearCollision:
    """Vehicles i < j whose rotor discs came within the clearance: the least disc distance (m) at time_ns."""

    i: int
    j: int
    distance_m: float
    time_ns: int


class RotorGeometry:
    """Rotor disc centres, normals and rims of vehicles from their simulated states."""

    def __init__(self, arm: float = QuadrotorParams().arm, radius: float = ROTOR_RADIUS):
        self.arm, self.radius = arm, radius
        self.offsets = np.array([[arm, 0, 0], [0, -arm, 0], [-arm, 0, 0], [0, arm, 0]], dtype=float)  # body frame

    @property
    def reach(self) -> float:
        """Farthest point of a disc from the body centre (m): no disc distance is below centre distance - 2 reach."""
        return self.arm + self.radius

    def discs(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres (4, 3), unit normal (3,), rim points (4, RIM_POINTS, 3)) in K_E of one vehicle's state."""
        rot = rot_from_quat(np.asarray(state[QUAT], dtype=float))
        centres = state[POS] + self.offsets @ rot.T
        rims = centres[:, None, :] + self.radius * (_RIM @ rot.T)[None, :, :]
        return centres, rot[:, 2], rims

    def disc_distance(self, a: np.ndarray, b: np.ndarray) -> float:
        """Least distance (m) between any rotor disc of the vehicle in state a and any of state b."""
        ca, na, ra = self.discs(a)
        cb, nb, rb = self.discs(b)
        return min(_rim_to_discs(ra, cb, nb, self.radius), _rim_to_discs(rb, ca, na, self.radius))


def _rim_to_discs(rims: np.ndarray, centres: np.ndarray, normal: np.ndarray, radius: float) -> float:
    """Least distance (m) from the rim points (k, m, 3) to the discs of the given centres (n, 3), one normal."""
    rel = rims.reshape(-1, 1, 3) - centres[None, :, :]  # (k m, n, 3)
    height = rel @ normal  # (k m, n): along the normal
    in_plane = rel - height[..., None] * normal
    radial = np.linalg.norm(in_plane, axis=-1)
    outside = np.maximum(radial - radius, 0.0)
    return float(np.sqrt(np.min(height * height + outside * outside)))


class ProximityMonitor:
    """Reports every pair of vehicles whose rotor discs come closer than clearance (m), once per approach: a
    pair is reported again only after its discs were farther than clearance in between."""

    def __init__(self, clearance: float, geometry: RotorGeometry | None = None):
        if not clearance >= 0.0:
            raise ValueError("clearance must be a non-negative distance")
        self.clearance = clearance
        self.geometry = geometry or RotorGeometry()
        self._close: set[tuple[int, int]] = set()

    def check(self, states: list[np.ndarray], time_ns: int) -> list[NearCollision]:
        """The pairs that came within the clearance at this instant (not already within it before)."""
        positions = np.array([s[POS] for s in states])
        diff = positions[:, None, :] - positions[None, :, :]
        centre = np.sqrt(np.sum(diff * diff, axis=-1))
        candidates = np.argwhere(np.triu(centre < 2.0 * self.geometry.reach + self.clearance, 1))
        close_now: set[tuple[int, int]] = set()
        found = []
        for i, j in candidates:
            pair = (int(i), int(j))
            distance = self.geometry.disc_distance(states[i], states[j])
            if distance < self.clearance:
                close_now.add(pair)
                if pair not in self._close:
                    found.append(NearCollision(pair[0], pair[1], distance, time_ns))
        self._close = close_now
        return found

"""A formation-change problem (4.4): starts, targets, malfunctioning vehicles and obstacles; its seeded families.

The instance file is JSON (positions in K_E, metres, z up):

    {"starts": [[x, y, z], ...],          # one row per vehicle, vehicle i at starts[i]
     "targets": [[x, y, z], ...],         # one row per working vehicle
     "malfunctioning": [i, ...],          # optional: vehicles that hold their start and take no part
     "obstacles": [[x, y, z], ...],       # optional: static points to keep ds from
     "ds": 0.45,                          # safety distance, m
     "v_max": 1.0}                        # optional: speed limit, m/s (default 1)

len(targets) must equal len(starts) - len(malfunctioning).
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formation.distance import PREMISE_C, min_pairwise_distance

#: The thesis's examples: safety distance (m) and speed limit (m/s), L7421 and L7502.
THESIS_DS = 0.45
THESIS_V_MAX = 1.0


@dataclass(frozen=True)
class Instance:
    """Starts (N x 3, m), targets ((N - K) x 3, m), the K malfunctioning vehicles' indices, obstacles (m)."""

    starts: np.ndarray
    targets: np.ndarray
    ds: float = THESIS_DS
    v_max: float = THESIS_V_MAX
    malfunctioning: tuple[int, ...] = ()
    obstacles: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))

    def __post_init__(self):
        object.__setattr__(self, "starts", np.asarray(self.starts, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "targets", np.asarray(self.targets, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "obstacles", np.asarray(self.obstacles, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "malfunctioning", tuple(sorted(int(i) for i in self.malfunctioning)))
        if len(set(self.malfunctioning)) != len(self.malfunctioning) or any(
                not 0 <= i < len(self.starts) for i in self.malfunctioning):
            raise ValueError("malfunctioning must be distinct vehicle indices")
        if len(self.targets) != len(self.starts) - len(self.malfunctioning):
            raise ValueError(f"{len(self.targets)} targets for {len(self.starts) - len(self.malfunctioning)} "
                             "working vehicles")
        if self.ds <= 0 or self.v_max <= 0:
            raise ValueError("ds and v_max must be positive")

    @property
    def movers(self) -> np.ndarray:
        """Indices of the working vehicles."""
        return np.setdiff1d(np.arange(len(self.starts)), np.asarray(self.malfunctioning, dtype=np.int64))

    @property
    def fixed_points(self) -> np.ndarray:
        """Points every motion keeps ds from: the malfunctioning vehicles and the obstacles (m)."""
        return np.vstack([self.starts[list(self.malfunctioning)], self.obstacles])

    def premise_violation(self, c: float = PREMISE_C) -> tuple[str, tuple[int, int]] | None:
        """None when (4.10) holds with c; otherwise why and the offending pair (vehicles, or target rows where
        rows from len(targets) on are the fixed points)."""
        for name, points in (("starts", self.starts), ("targets", np.vstack([self.targets, self.fixed_points]))):
            if len(points) < 2:
                continue
            dist, i, j = min_pairwise_distance(points)
            if dist <= c * self.ds:
                return (f"premise violated: {name} {i} and {j} are {dist:.4f} m apart, (4.10) needs more than "
                        f"{c * self.ds:.4f} m", (i, j))
        return None

    def to_json(self) -> dict:
        """The instance as the documented JSON object."""
        return {"starts": self.starts.tolist(), "targets": self.targets.tolist(),
                "malfunctioning": list(self.malfunctioning), "obstacles": self.obstacles.tolist(),
                "ds": self.ds, "v_max": self.v_max}

    @classmethod
    def from_json(cls, data: dict) -> "Instance":
        """An instance from the documented JSON object."""
        return cls(starts=data["starts"], targets=data["targets"], ds=float(data["ds"]),
                   v_max=float(data.get("v_max", THESIS_V_MAX)), malfunctioning=tuple(data.get("malfunctioning", ())),
                   obstacles=data.get("obstacles", np.empty((0, 3))))

    @classmethod
    def load(cls, path: Path) -> "Instance":
        """Read an instance file."""
        return cls.from_json(json.loads(Path(path).read_text()))


def _spaced_points(rng: np.random.Generator, count: int, low: np.ndarray, high: np.ndarray, spacing: float,
                   keep_from: np.ndarray | None = None) -> np.ndarray:
    """count points uniform in the box [low, high] (m), pairwise and from keep_from farther than spacing (m)."""
    points = np.empty((0, 3))
    avoid = np.empty((0, 3)) if keep_from is None else keep_from
    for _ in range(20000 * count):
        if len(points) == count:
            return points
        p = rng.uniform(low, high)
        others = np.vstack([points, avoid])
        if len(others) == 0 or np.min(np.linalg.norm(others - p, axis=1)) > spacing:
            points = np.vstack([points, p])
    raise ValueError(f"could not place {count} points {spacing} m apart in the box {low}..{high}")


def _box_side(count: int, ds: float) -> float:
    """Side (m) of the square the examples spread count vehicles over: 1.5 c ds sqrt(count)."""
    return 1.5 * PREMISE_C * ds * math.sqrt(count)


def scattered_instance(vehicles: int, seed: int, ds: float = THESIS_DS, c: float = PREMISE_C) -> Instance:
    """The thesis's first example (4.6.1): random 3D starts, random targets in a horizontal plane.

    Starts in a box of side L = 1.5 c ds sqrt(N) (x, y) by max(2 m, L/2) (z) whose floor is 1 m up; targets in
    the box's middle plane; both spaced more than c ds (the premise (4.10)).
    """
    rng = np.random.default_rng(seed)
    side = _box_side(vehicles, ds)
    height = max(2.0, side / 2)
    low = np.array([-side / 2, -side / 2, 1.0])
    high = np.array([side / 2, side / 2, 1.0 + height])
    starts = _spaced_points(rng, vehicles, low, high, c * ds)
    mid = 1.0 + height / 2
    targets = _spaced_points(rng, vehicles, np.array([low[0], low[1], mid]), np.array([high[0], high[1], mid]),
                             c * ds)
    return Instance(starts=starts, targets=targets, ds=ds)


def obstacle_instance(vehicles: int, malfunctioning: int, seed: int, ds: float = THESIS_DS,
                      c: float = PREMISE_C) -> Instance:
    """The thesis's second example (4.6.2): K of N vehicles malfunction, the others go to two planes above them.

    The K malfunctioning vehicles hover in a row 1.5 m apart at the top of the starts' box (as in
    `scattered_instance`), each with a working vehicle 0.8 m below it; the other starts are random below them.
    The targets lie in two horizontal planes 1.7 m and 1.7 m + 1.05 c ds above the row, all where the first
    malfunctioning vehicle shades them from the vehicle below it (within 0.9 ds of its straight route), so that
    this vehicle cannot fly straight to any target: the plan must route it around (4.35).
    """
    rng = np.random.default_rng(seed)
    side = _box_side(vehicles, ds)
    height = max(2.0, side / 2)
    top = 1.0 + height
    row = np.array([[1.5 * (k - (malfunctioning - 1) / 2), 0.0, top] for k in range(malfunctioning)])
    below = row - np.array([0.0, 0.0, 0.8])
    low = np.array([-side / 2, -side / 2, 1.0])
    high = np.array([side / 2, side / 2, top - 0.8])
    others = _spaced_points(rng, vehicles - 2 * malfunctioning, low, high, c * ds, keep_from=np.vstack([row, below]))
    starts = np.vstack([row, below, others])
    shade_from, shade = below[0], row[0]
    count = vehicles - malfunctioning
    planes = (top + 1.7, top + 1.7 + 1.05 * c * ds)
    targets = np.empty((0, 3))
    for plane, wanted in zip(planes, (count // 2, count - count // 2)):
        reach = 1.2 * (plane - shade_from[2]) * math.tan(math.asin(0.9 * ds / (shade[2] - shade_from[2])))
        placed = np.empty((0, 3))
        for _ in range(200000):
            if len(placed) == wanted:
                break
            p = np.array([*(shade[:2] + rng.uniform(-reach, reach, 2)), plane])
            direction = p - shade_from
            along = np.clip((shade - shade_from) @ direction / (direction @ direction), 0.0, 1.0)
            shaded = np.linalg.norm(shade_from + along * direction - shade) < 0.9 * ds
            if shaded and (len(placed) == 0 or np.min(np.linalg.norm(placed - p, axis=1)) > c * ds):
                placed = np.vstack([placed, p])
        if len(placed) < wanted:
            raise ValueError(f"could not place {wanted} shaded targets {c * ds} m apart at z = {plane} m")
        targets = np.vstack([targets, placed])
    return Instance(starts=starts, targets=targets, ds=ds, malfunctioning=tuple(range(malfunctioning)))


def sphere_points(centre: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """Virtual targets on the sphere of radius (m) around centre (4.35's construction), about spacing (m) apart.

    Latitude rings pi r / spacing apart in arc length (rounded), round(2 pi r sin(theta) / spacing) points on
    each ring, one point at each pole: 49 points at r = 2 ds, spacing ds (the thesis's second example).
    """
    rings = max(1, round(math.pi * radius / spacing))
    points = [np.array([0.0, 0.0, -radius]), np.array([0.0, 0.0, radius])]
    for k in range(1, rings):
        theta = math.pi * k / rings
        count = max(1, round(2 * math.pi * radius * math.sin(theta) / spacing))
        phase = 0.5 * (k % 2) * 2 * math.pi / count
        for m in range(count):
            phi = phase + 2 * math.pi * m / count
            points.append(radius * np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                                             -math.cos(theta)]))
    return np.asarray(centre, dtype=np.float64) + np.array(points)

"""The TFT sensor units of section 3.3, world side: what each unit reports, per frame (50 Hz) and per LED marker.

A unit is a lensless pinhole camera: the phototransistor is the pinhole, the TFT panel (320 x 240 px) the
image plane, P = K R [I | -c] (3.4). Each LED blinks with its own PWM frequency, which is its id: there is no
correspondence problem. For every marker it tracks, the unit keeps a transparent window of whole pixels
around the marker's projection and reports the window's centre (u, v) and area (px^2).

The model (numbers in `UnitSpec`, reasons beside them):

- Window size. The LEDs are diffused, equally bright in every direction, so a marker's light at the unit
  falls with the square of its distance d (m). The unit widens the window to keep the phototransistor's
  signal: a square of side s = ceil(side_at_1m_px * d) px, area proportional to d^2. Markers that would need
  a window wider than max_side_px are too dim to be detected.
- Window centre. Each of the four edges is the integer pixel boundary nearest to the projection's edge
  u -+ s/2, v -+ s/2 plus a gaussian jitter (the phototransistor noise, seen by the tracking loop), whose
  standard deviation grows with the window: jitter_px * s / 10 px. The centre ((l + r) / 2, (t + b) / 2) is
  sub-pixel (half pixels) although the window is whole pixels; the area (r - l) (b - t) is reported with it.
  Beyond the rounding's 1/24 px^2 its variance is proportional to the area, the premise of the weightings
  (3.15) and (3.19) (`UnitSpec.centre_std_px`).
- Visibility. The projection must fall on the panel (in front of the pinhole) and the segment from the
  marker to the pinhole must not pass through the vehicle's body, a flat box centred at the centre of
  gravity (body frame FLU): a unit below the vehicle's plane sees only the markers on its side.
- Tracking. If the projection moves more than max_step_px between frames the window loses the light: the
  unit scans for acquire_frames frames without a reading, then locks with a window of search_side_px that
  halves each frame down to its steady size (the transient of Fig. 3.9). A window predicted by the central
  unit (back-projection, 3.5.1) within predict_tolerance_px of the projection is locked at once, at its
  steady size, in the frame it is given.

Calibration of the noise to the thesis: with jitter_px = 0.4 a single static marker anywhere in the room
interior reconstructs by the plain LS (3.13) to about 1 cm RMS (the thesis: "about 1 cm when the marker is
stationary"); see `quadstack bench positioning` (single_marker_rms_cm). Window sides are 6-14 px there.

Frames: K_E z up (m); camera frame +z along the view, +x along u (columns), +y along v (rows). All randomness
comes from the numpy Generator passed in; `observe` draws the same numbers whatever is visible.
"""

import math
from typing import NamedTuple

import numpy as np

from frames.room import SIZE_M, UNIT_INSET_M, unit_poses

IMAGE_SIZE_PX = (320, 240)  # Table 3.2's panel, columns x rows


class UnitSpec(NamedTuple):
    """Window and tracking behaviour of a sensor unit (the thesis gives no figures; these are chosen)."""

    side_at_1m_px: float = 2.0  # steady window side 1 m away: 8 px at 4 m, the room's typical range
    max_side_px: int = 32  # dimmer markers (wider windows) are not detected: beyond 16 m
    jitter_px: float = 0.4  # std of each window edge for a 10 px window (scales with the side): ~1 cm RMS
    max_step_px: float = 4.0  # px per frame the window can follow: 200 px/s, about 1.2 rad/s across the view
    acquire_frames: int = 10  # frames without a reading after a loss: a 0.2 s scan of the panel
    search_side_px: int = 32  # window side right after a scan; halves each frame to the steady side
    predict_tolerance_px: float = 4.0  # a predicted window this close to the projection locks at once

    def centre_std_px(self, area):
        """Approximate standard deviation (px) of each window-centre coordinate for a window of `area` px^2:
        two edges with independent jitter and rounding, (sigma_edge^2 + 1/12) / 2 (the rounding is correlated,
        up to 1/12, when the jitter is much below a pixel)."""
        edge = self.jitter_px * np.sqrt(area) / 10.0
        return np.sqrt((edge**2 + 1.0 / 12.0) / 2.0)


class Vehicle(NamedTuple):
    """A vehicle's LED markers (body frame FLU, m, relative to the centre of gravity) and its body, a box."""

    markers_body: np.ndarray  # (n, 3)
    marker_ids: tuple  # the markers' PWM frequencies, Hz: their identities
    body_half_extents: tuple | None  # m, box centred at the CoG along body x, y, z; None: no body


def thesis_vehicle(index: int = 0) -> Vehicle:
    """Section 3.6's quadrotor: four markers on the corners of a square with a 20 cm diagonal, its centre 3 cm
    above the CoG, the diagonals along the arms (+x, +y, -x, -y, i.e. motors 1, 4, 3, 2). The body is the
    central hub with the battery, a 16 x 16 x 5 cm box: the markers sit on the arms, 2 cm beyond it and 5 mm
    above it. PWM ids 2000 + 100 (4 index + j) Hz keep every vehicle's LEDs distinct."""
    points = np.array([[0.1, 0.0, 0.03], [0.0, 0.1, 0.03], [-0.1, 0.0, 0.03], [0.0, -0.1, 0.03]])
    ids = tuple(2000 + 100 * (4 * index + j) for j in range(4))
    return Vehicle(points, ids, (0.08, 0.08, 0.025))


class Reading(NamedTuple):
    """One marker in one unit's image in one frame."""

    unit_id: int
    marker_id: int  # PWM frequency, Hz
    u: float  # window centre, px (column, to the right)
    v: float  # window centre, px (row, downwards)
    area: int  # window area, px^2


class Track(NamedTuple):
    """A unit's tracking state of one marker."""

    uv: tuple  # projection in the last frame, px
    side: float  # window side in the last frame, px (0 while scanning)
    wait: int  # frames of scanning left; 0 when locked, -1 when not tracked


UNTRACKED = Track((), 0.0, -1)


def box_hit(start: np.ndarray, end: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Whether each segment start[i] -> end (body frame, m) passes through the box |x| <= half (slab test)."""
    d = end - start
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - start) / d
        t2 = (half - start) / d
    lo = np.where(d == 0.0, np.where(np.abs(start) <= half, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(d == 0.0, np.where(np.abs(start) <= half, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(lo.max(axis=1), 1e-9)
    leave = np.minimum(hi.min(axis=1), 1.0)
    return enter <= leave


class SensorUnit(NamedTuple):
    """A sensor unit's true pose and intrinsics: K (3, 3) px, R (3, 3) K_E -> camera, c (3,) pinhole in K_E, m."""

    unit_id: int
    K: np.ndarray
    R: np.ndarray
    c: np.ndarray
    spec: UnitSpec = UnitSpec()

    def project(self, points) -> np.ndarray:
        """Pixels (n, 2) of K_E points (n, 3) by (3.4); NaN behind the pinhole."""
        pc = (np.asarray(points, float) - self.c) @ self.R.T
        h = pc @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = h[..., :2] / h[..., 2:3]
        return np.where(pc[..., 2:3] > 0, uv, np.nan)

    def observe(self, tracks: dict | None, vehicle: Vehicle, position, rotation, rng: np.random.Generator,
                predicted: dict | None = None) -> tuple[list[Reading], dict]:
        """One frame: the readings of the vehicle's markers and the new tracking state.

        position: CoG in K_E (m); rotation: (3, 3) body FLU -> K_E. tracks: marker id -> Track from the
        previous frame; None means a unit already tracking every visible marker at its steady window (static
        scenes, benchmarks); {} a unit that tracks nothing yet. predicted: marker id -> (u, v) px, the central
        unit's predicted window for this frame. Draws 4 standard normals per marker from rng.
        """
        spec = self.spec
        rotation = np.asarray(rotation, float)
        world = np.asarray(position, float) + vehicle.markers_body @ rotation.T
        uv = self.project(world)
        noise = rng.standard_normal((len(world), 4))
        steady = np.ceil(spec.side_at_1m_px * np.linalg.norm(self.c - world, axis=1))
        w, h = IMAGE_SIZE_PX
        seen = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h) & (steady <= spec.max_side_px)
        if vehicle.body_half_extents is not None:
            pinhole_body = rotation.T @ (self.c - np.asarray(position, float))
            seen &= ~box_hit(vehicle.markers_body, pinhole_body, np.asarray(vehicle.body_half_extents, float))
        readings, new_tracks = [], {}
        for i, marker_id in enumerate(vehicle.marker_ids):
            if seen[i]:
                old = None if tracks is None else tracks.get(marker_id, UNTRACKED)
                hint = None if predicted is None else predicted.get(marker_id)
                track = self._track(old, uv[i], steady[i], hint)
                new_tracks[marker_id] = track
                if track.wait == 0:
                    readings.append(self._window(marker_id, uv[i], track.side, noise[i]))
        return readings, new_tracks

    def _track(self, old: Track | None, uv: np.ndarray, steady: float, hint) -> Track:
        """This frame's tracking state of a visible marker at projection uv (px) with a steady window side of
        steady (px). old: last frame's state (None: steady tracking); hint: predicted window (px) or None."""
        spec = self.spec
        if old is None or hint is not None and math.dist(hint, uv) <= spec.predict_tolerance_px:
            return Track(tuple(uv), steady, 0)
        if old.wait == 0 and math.dist(old.uv, uv) <= spec.max_step_px:
            return Track(tuple(uv), max(steady, math.floor(old.side / 2)), 0)
        wait = spec.acquire_frames if old.wait <= 0 else old.wait - 1  # lost or newly in view: scan
        return Track(tuple(uv), 0.0, wait) if wait > 0 else Track(tuple(uv), float(spec.search_side_px), 0)

    def _window(self, marker_id: int, uv: np.ndarray, side: float, noise: np.ndarray) -> Reading:
        """The window of whole pixels around uv (px) and its reading; noise: 4 standard normals."""
        sigma = self.spec.jitter_px * side / 10.0
        left = math.floor(uv[0] - side / 2 + sigma * noise[0] + 0.5)
        right = max(math.floor(uv[0] + side / 2 + sigma * noise[1] + 0.5), left + 1)
        top = math.floor(uv[1] - side / 2 + sigma * noise[2] + 0.5)
        bottom = max(math.floor(uv[1] + side / 2 + sigma * noise[3] + 0.5), top + 1)
        return Reading(self.unit_id, marker_id, (left + right) / 2, (top + bottom) / 2, (right - left) * (bottom - top))


def corner_units(room=SIZE_M, inset: float = UNIT_INSET_M, ceiling_unit: bool = False, K=None,
                 spec: UnitSpec = UnitSpec()) -> list[SensorUnit]:
    """The room's sensor units (frames/room.py: four at the upper corners, `inset` m from the walls and the
    ceiling, pointing at the centre; optionally a fifth on the ceiling pointing down), unit id = index. K
    defaults to the middle of Table 3.2's ranges."""
    K = np.array([[169.98, 0.3, 160.08], [0.0, 170.6, 113.28], [0.0, 0.0, 1.0]]) if K is None else np.asarray(K)
    return [SensorUnit(i, K.copy(), R, c, spec) for i, (c, R) in enumerate(unit_poses(room, inset, ceiling_unit))]

"""A positioning sensor unit as a lensless pinhole camera (3.3.1, 3.4): the phototransistor is the pinhole,
the TFT panel the image plane. P = K R [I | -c] (3.4) maps a K_E point (m) to pixels.

Camera frame: +z along the viewing direction, +x along the image's u axis (columns, to the right), +y
along v (rows, downwards). R turns K_E vectors into the camera frame; c is the pinhole in K_E (m).
"""

from typing import NamedTuple

import numpy as np

#: Table 3.2's panel: 320 x 240 pixels on 11.52 x 8.64 cm.
IMAGE_SIZE_PX = (320, 240)
PANEL_SIZE_M = (0.1152, 0.0864)
PIXELS_PER_M = IMAGE_SIZE_PX[0] / PANEL_SIZE_M[0]  # 2777.8 px/m, the same along both axes


def calibration_matrix(alpha_x: float, alpha_y: float, x0: float, y0: float, skew: float = 0.0) -> np.ndarray:
    """K of (3.5): focal lengths and image centre in pixels, skew s."""
    return np.array([[alpha_x, skew, x0], [0.0, alpha_y, y0], [0.0, 0.0, 1.0]])


#: The middle of Table 3.2's ranges: alpha 169.98 / 170.6 px (f = 6.12 cm), centre (160.1, 113.3), s 0.3.
NOMINAL_K = calibration_matrix(169.98, 170.6, 160.08, 113.28, 0.3)


def look_at_rotation(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """R whose camera +z points from `position` to `target` (K_E, m), image rows (+y) pointing as far
    down as possible (so the picture is upright). Looking straight along `up`, a fixed +x is chosen."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))  # right, seen along z with up above
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.vstack([x, y, z])


class Camera(NamedTuple):
    K: np.ndarray  # (3, 3) calibration matrix, pixels
    R: np.ndarray  # (3, 3) K_E -> camera frame
    c: np.ndarray  # (3,) pinhole in K_E, m

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix of (3.4)."""
        return self.K @ self.R @ np.hstack([np.eye(3), -self.c.reshape(3, 1)])

    def to_camera(self, points) -> np.ndarray:
        """K_E points (n, 3) or (3,) in the camera frame (m)."""
        return (np.asarray(points, float) - self.c) @ self.R.T

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (n, 2) or (2,) of K_E points; NaN for points behind the pinhole."""
        pc = self.to_camera(points)
        h = pc @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = h[..., :2] / h[..., 2:3]
        return np.where(pc[..., 2:3] > 0, uv, np.nan)

    def in_image(self, uv) -> np.ndarray:
        """Whether pixel coordinates fall on the panel."""
        uv = np.asarray(uv, float)
        w, h = IMAGE_SIZE_PX
        return (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)

    def ray(self, uv) -> tuple[np.ndarray, np.ndarray]:
        """The projecting ray of a pixel: (origin c, unit direction in K_E)."""
        d = self.R.T @ np.linalg.solve(self.K, np.array([uv[0], uv[1], 1.0]))
        return self.c.copy(), d / np.linalg.norm(d)


def default_units(room=(6.0, 6.0, 4.0), inset: float = 0.1, ceiling_unit: bool = False,
                  K: np.ndarray = NOMINAL_K) -> list[Camera]:
    """The default room (ARCHITECTURE.md): four units at the upper corners (inset from the walls and the
    ceiling) pointing at the room's centre; optionally a fifth at the middle of the ceiling pointing down."""
    w, d, h = room
    target = np.array([0.0, 0.0, h / 2])
    units = []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        c = np.array([sx * (w / 2 - inset), sy * (d / 2 - inset), h - inset])
        units.append(Camera(K.copy(), look_at_rotation(c, target), c))
    if ceiling_unit:
        c = np.array([0.0, 0.0, h - inset])
        units.append(Camera(K.copy(), look_at_rotation(c, [0.0, 0.0, 0.0]), c))
    return units

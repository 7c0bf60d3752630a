"""A positioning sensor unit as a lensless pinhole camera (3.3.1, 3.4): the phototransistor is the pinhole,
the TFT panel the image plane. P = K R [I | -c] (3.4) maps a K_E point (m) to pixels.

Camera frame: +z along the viewing direction, +x along the image's u axis (columns, to the right), +y
along v (rows, downwards). R turns K_E vectors into the camera frame; c is the pinhole in K_E (m).
"""

from typing import NamedTuple

import numpy as np

from frames.room import SIZE_M, UNIT_INSET_M, unit_poses

#: Table 3.2's panel: 320 x 240 pixels on 11.52 x 8.64 cm.
IMAGE_SIZE_PX = (320, 240)
PANEL_SIZE_M = (0.1152, 0.0864)
PIXELS_PER_M = IMAGE_SIZE_PX[0] / PANEL_SIZE_M[0]  # 2777.8 px/m, the same along both axes


def calibration_matrix(alpha_x: float, alpha_y: float, x0: float, y0: float, skew: float = 0.0) -> np.ndarray:
    """K of (3.5): focal lengths and image centre in pixels, skew s."""
    return np.array([[alpha_x, skew, x0], [0.0, alpha_y, y0], [0.0, 0.0, 1.0]])


#: The middle of Table 3.2's ranges: alpha 169.98 / 170.6 px (f = 6.12 cm), centre (160.1, 113.3), s 0.3.
NOMINAL_K = calibration_matrix(169.98, 170.6, 160.08, 113.28, 0.3)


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


def default_units(room=SIZE_M, inset: float = UNIT_INSET_M, ceiling_unit: bool = False,
                  K: np.ndarray = NOMINAL_K) -> list[Camera]:
    """The room's sensor units as cameras (frames/room.py: four at the upper corners, `inset` m from the walls
    and the ceiling, pointing at the centre; optionally a fifth at the middle of the ceiling pointing down)."""
    return [Camera(K.copy(), R, c) for c, R in unit_poses(room, inset, ceiling_unit)]

"""Sensor-unit calibration (3.4): the calibration object from its measured pairwise distances (3.4.1,
(3.1)-(3.3)), then per unit the projection matrix P = K R [I | -c] (3.4) from the marker's averaged readings
on the object's vertices (normalised DLT), factored into K (3.5), R and c by RQ decomposition. With the object
stood at several placements, `calibrate_units` refines every unit, the placements and the object's shape in
one weighted least-squares problem. Pure functions; the file is `calibration_file`'s.

Vertices are indexed from 0 here: vertex k of Table 3.1 is index k - 1. The object frame is the one the
thesis fixes (its K_E): vertex 1 at the origin, vertex 2 on the +x axis, vertex 3 in the z = 0 plane with
y > 0, and the vertices after the third above z = 0 on average (the object stands on the floor): of the
mirror images the distances cannot tell apart, that one.
"""

from typing import NamedTuple

import numpy as np
from scipy.linalg import rq
from scipy.optimize import least_squares
from scipy.sparse.csgraph import shortest_path
from scipy.spatial.transform import Rotation

from positioning.camera import PIXELS_PER_M, Camera, calibration_matrix

#: Table 3.1, the reconstructed calibration object (m, object frame): four vertices on the floor, four about
#: 73 cm above. The default test object.
TABLE_3_1 = np.array([
    [0.0, 0.0, 0.0],
    [79.02, 0.0, 0.0],
    [102.02, 138.30, 0.0],
    [-16.85, 158.24, 0.0],
    [-0.55, 138.86, 72.82],
    [74.06, 127.73, 72.80],
    [72.62, 7.63, 72.92],
    [12.95, 8.52, 72.97],
]) / 100.0

#: The coordinates Table 3.1 marks with * (held at zero, not decision variables), as (vertex index, axis):
#: x, y, z of vertex 1, y and z of vertex 2, z of vertex 3. This is exactly the gauge: the six coordinates a
#: rigid motion would otherwise move. Vertex 4's z is estimated (Table 3.1 prints it as 0 without a *).
GAUGE = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

Pairs = dict[tuple[int, int], float]


def pairwise_distances(points) -> Pairs:
    """Every pair's distance {(i, j): m}, i < j, of points (n, 3) in m."""
    p = np.asarray(points, float)
    n = len(p)
    return {(i, j): float(np.linalg.norm(p[i] - p[j])) for i in range(n) for j in range(i + 1, n)}


def table_3_1_distances() -> Pairs:
    """All 28 pairwise distances of Table 3.1's object (m): the "measurements" of the default object."""
    return pairwise_distances(TABLE_3_1)


def classical_mds(distance_matrix: np.ndarray, dim: int = 3) -> np.ndarray:
    """Points (n, dim), in an arbitrary frame, whose distances best match a complete (n, n) matrix (m)."""
    d2 = np.asarray(distance_matrix, float) ** 2
    n = len(d2)
    centring = np.eye(n) - np.ones((n, n)) / n
    gram = -0.5 * centring @ d2 @ centring
    values, vectors = np.linalg.eigh(gram)
    top = np.argsort(values)[::-1][:dim]
    return vectors[:, top] * np.sqrt(np.clip(values[top], 0.0, None))


def to_gauge(points) -> np.ndarray:
    """The same rigid shape (up to a mirror image) in the object frame of the module docstring."""
    p = np.asarray(points, float)
    p = p - p[0]
    x = p[1] / np.linalg.norm(p[1])
    z = np.cross(x, p[2])
    z /= np.linalg.norm(z)
    frame = np.vstack([x, np.cross(z, x), z])
    q = p @ frame.T
    if q[3:, 2].sum() < 0:  # the mirror image with the object above the floor
        q[:, 2] *= -1
    return q


def initial_guess(distances: Pairs, n_points: int) -> np.ndarray:
    """Points (n, 3) in the object frame from classical MDS. Pairs without a measurement take the shortest
    path through measured ones (an upper bound; exact for a complete set)."""
    graph = np.zeros((n_points, n_points))
    for (i, j), d in distances.items():
        graph[i, j] = graph[j, i] = d
    full = shortest_path(graph, method="D", directed=False)
    if not np.all(np.isfinite(full)):
        raise ValueError("the distance graph is not connected")
    return to_gauge(classical_mds(full))


def _object_problem(distances: Pairs, n_points: int, fixed):
    pairs = np.array(list(distances), int).reshape(-1, 2)
    measured2 = np.array(list(distances.values()), float) ** 2
    free = np.ones((n_points, 3), bool)
    for vertex, axis in fixed:
        free[vertex, axis] = False
    columns = -np.ones((n_points, 3), int)
    columns[free] = np.arange(free.sum())
    rows = np.arange(len(pairs))

    def unpack(v):
        p = np.zeros((n_points, 3))
        p[free] = v
        return p

    def residual(v):
        """e of (3.2) before squaring: measured minus estimated squared distance (m^2)."""
        p = unpack(v)
        diff = p[pairs[:, 0]] - p[pairs[:, 1]]
        return measured2 - np.einsum("ij,ij->i", diff, diff)

    def jacobian(v):
        p = unpack(v)
        diff = p[pairs[:, 0]] - p[pairs[:, 1]]
        jac = np.zeros((len(pairs), free.sum() + 1))  # the last column collects fixed coordinates
        for axis in range(3):
            jac[rows, columns[pairs[:, 0], axis]] -= 2.0 * diff[:, axis]
            jac[rows, columns[pairs[:, 1], axis]] += 2.0 * diff[:, axis]
        return jac[:, :-1]

    return pairs, free, unpack, residual, jacobian


def reconstruct_object(distances: Pairs, n_points: int, fixed=GAUGE, initial=None) -> tuple[np.ndarray, Pairs]:
    """The object (n, 3) in m, object frame, minimising (3.3) over the coordinates not in `fixed`
    ((vertex, axis) pairs held at zero), and its residuals {(i, j): measured minus reconstructed distance, m}.
    `initial` (n, 3) defaults to `initial_guess`."""
    pairs, free, unpack, residual, jacobian = _object_problem(distances, n_points, fixed)
    if len(pairs) < free.sum():
        raise ValueError(f"{len(pairs)} distances cannot fix {free.sum()} coordinates")
    start = initial_guess(distances, n_points) if initial is None else np.asarray(initial, float)
    fit = least_squares(residual, start[free], jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    p = unpack(fit.x)
    for axis, sign in ((0, p[1, 0]), (1, p[2, 1]), (2, p[3:, 2].sum())):  # the mirror images have equal cost
        if sign < 0:
            p[:, axis] *= -1
    return p, {(int(i), int(j)): d - float(np.linalg.norm(p[i] - p[j])) for (i, j), d in distances.items()}


def object_covariance(points, pairs, sigma_m: float, fixed=GAUGE) -> np.ndarray:
    """First-order covariance (3n, 3n) in m^2 of `reconstruct_object`'s points (n, 3) when each measured
    distance of `pairs` has independent error of sigma_m (m); zero rows and columns for fixed coordinates."""
    p = np.asarray(points, float)
    distances = {tuple(pair): float(np.linalg.norm(p[pair[0]] - p[pair[1]])) for pair in pairs}
    _, free, _, _, jacobian = _object_problem(distances, len(p), fixed)
    jac = jacobian(p[free])
    gain = np.linalg.solve(jac.T @ jac, jac.T)  # d(free coordinates) / d(measured squared distance)
    d = np.array(list(distances.values()))
    cov_free = (gain * (2.0 * d * sigma_m) ** 2) @ gain.T  # d(d^2) = 2 d dd
    index = np.flatnonzero(free.ravel())
    cov = np.zeros((3 * len(p), 3 * len(p)))
    cov[np.ix_(index, index)] = cov_free
    return cov


def _normalising_transform(points: np.ndarray) -> np.ndarray:
    """Hartley's similarity: centroid to the origin, mean distance from it sqrt(dim)."""
    dim = points.shape[1]
    centre = points.mean(axis=0)
    scale = np.sqrt(dim) / np.linalg.norm(points - centre, axis=1).mean()
    t = np.eye(dim + 1)
    t[:dim, :dim] *= scale
    t[:dim, dim] = -scale * centre
    return t


def dlt(points_world, pixels) -> np.ndarray:
    """P (3, 4), Frobenius norm 1, from at least six K_E points (n, 3, m) not all on a plane and their
    pixels (n, 2): the normalised direct linear transformation (Hartley and Zisserman, algorithm 7.1)."""
    x = np.asarray(points_world, float)
    u = np.asarray(pixels, float)
    if len(x) < 6:
        raise ValueError(f"the DLT needs at least 6 points, got {len(x)}")
    tx, tu = _normalising_transform(x), _normalising_transform(u)
    xh = np.hstack([x, np.ones((len(x), 1))]) @ tx.T
    uh = np.hstack([u, np.ones((len(u), 1))]) @ tu.T
    zero = np.zeros_like(xh)
    a = np.vstack([np.hstack([zero, -xh, uh[:, 1:2] * xh]), np.hstack([xh, zero, -uh[:, 0:1] * xh])])
    p = np.linalg.solve(tu, np.linalg.svd(a)[2][-1].reshape(3, 4) @ tx)
    return p / np.linalg.norm(p)


def factor_projection(P) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K (upper triangular, positive diagonal, K[2, 2] = 1, px), R (K_E -> camera, det +1) and the centre
    c (K_E, m) with P proportional to K R [I | -c] (3.4), by RQ decomposition of P's left 3 x 3."""
    P = np.asarray(P, float)
    if np.linalg.det(P[:, :3]) < 0:  # P is known up to scale; the sign making det R = +1
        P = -P
    k, r = rq(P[:, :3])
    signs = np.diag(np.sign(np.diag(k)))
    k, r = k @ signs, signs @ r
    c = -np.linalg.solve(P[:, :3], P[:, 3])
    return k / k[2, 2], r, c


class UnitCalibration(NamedTuple):
    K: np.ndarray  # (3, 3) px
    R: np.ndarray  # (3, 3) K_E -> camera frame
    c: np.ndarray  # (3,) pinhole in K_E, m
    rms_reprojection_px: float  # over the calibration points
    table_3_2: dict  # x0, y0, alpha_x, alpha_y (px), f_cm, s (px)

    @property
    def camera(self) -> Camera:
        return Camera(self.K, self.R, self.c)


def table_3_2(K) -> dict:
    """Table 3.2's quantities of a K: image centre, focal lengths and skew in px, and f in cm, the mean of
    alpha_x and alpha_y over the panel's pixel pitch (320 x 240 px on 11.52 x 8.64 cm: 27.78 px/mm both ways)."""
    return {"x0": float(K[0, 2]), "y0": float(K[1, 2]), "alpha_x": float(K[0, 0]), "alpha_y": float(K[1, 1]),
            "f_cm": float(100.0 * (K[0, 0] + K[1, 1]) / 2.0 / PIXELS_PER_M), "s": float(K[0, 1])}


def _camera_parameters(theta: np.ndarray, reference: np.ndarray) -> Camera:
    """theta = (alpha_x, alpha_y, x0, y0, s, rotation vector w (rad), c (m)), R = exp([w]x) reference."""
    K = calibration_matrix(*theta[:5])
    return Camera(K, Rotation.from_rotvec(theta[5:8]).as_matrix() @ reference, theta[8:11])


def _theta(camera: Camera) -> np.ndarray:
    K = camera.K
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]], np.zeros(3), camera.c])


def refine_camera(camera: Camera, points_world, pixels) -> Camera:
    """The camera minimising the sum of squared reprojection errors (px^2) over its 11 parameters (K's five,
    R, c), starting from `camera`."""
    x, u = np.asarray(points_world, float), np.asarray(pixels, float)

    def residual(theta):
        return (_camera_parameters(theta, camera.R).project(x) - u).ravel()

    fit = least_squares(residual, _theta(camera), method="lm", x_scale="jac", xtol=1e-14, ftol=1e-14)
    return _camera_parameters(fit.x, camera.R)


def estimate_projection(points_world, pixels, refine: bool = True) -> np.ndarray:
    """P (3, 4) from K_E points (n, 3, m) and their pixels (n, 2): the normalised DLT, then (if `refine`) the
    minimum of the reprojection error; scaled as K R [I | -c] of (3.4) is (K[2, 2] = 1, det R = +1)."""
    P = dlt(points_world, pixels)
    if refine:
        P = refine_camera(Camera(*factor_projection(P)), points_world, pixels).P
    return P / np.linalg.norm(P[2, :3]) * np.sign(np.linalg.det(P[:, :3]))


def calibrate_unit(points_world, pixels) -> UnitCalibration:
    """One sensor unit from the K_E points (n >= 6, m) the marker stood on and the unit's averaged readings
    (n, 2) px there. Rows with a NaN reading (the unit did not see that point) are left out."""
    x, u = np.asarray(points_world, float), np.asarray(pixels, float)
    seen = np.all(np.isfinite(u), axis=1)
    K, R, c = factor_projection(estimate_projection(x[seen], u[seen]))
    camera = Camera(K, R, c)
    rms = float(np.sqrt(np.mean(np.sum((camera.project(x[seen]) - u[seen]) ** 2, axis=1))))
    return UnitCalibration(K, R, c, rms, table_3_2(K))


def average_readings(readings) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex, the mean (..., 2) px of a unit's readings (..., m, 2) px and its standard error (..., 2) px
    (the readings' scatter over sqrt(m)); NaN readings (lost windows) are left out, and a vertex read fewer
    than twice gives NaN. The thesis: "Reliable measurements are acquired by averaging out a large number of
    data in each position"."""
    r = np.asarray(readings, float)
    seen = np.isfinite(r).all(axis=-1, keepdims=True)
    count = seen.sum(axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(seen, r, 0.0).sum(axis=-2) / np.where(count > 1, count, np.nan)
        spread = np.where(seen, r - np.expand_dims(mean, -2), 0.0)
        error = np.sqrt((spread**2).sum(axis=-2) / (count - 1) / count)
    return mean, error


class Placement(NamedTuple):
    """Where the calibration object stands: a K_E point is R x + t for x in the object frame (m)."""

    R: np.ndarray
    t: np.ndarray

    def apply(self, points) -> np.ndarray:
        return np.asarray(points, float) @ self.R.T + self.t


def triangulate(cameras, pixels) -> np.ndarray:
    """The K_E point (m) nearest, in the least-squares sense, to the projecting rays of its pixels (m, 2) in
    the cameras; NaN pixels are left out, and fewer than two rays give NaN."""
    normal, rhs = np.zeros((3, 3)), np.zeros(3)
    rays = 0
    for camera, uv in zip(cameras, np.asarray(pixels, float)):
        if np.all(np.isfinite(uv)):
            origin, direction = camera.ray(uv)
            across = np.eye(3) - np.outer(direction, direction)
            normal += across
            rhs += across @ origin
            rays += 1
    return np.linalg.solve(normal, rhs) if rays >= 2 else np.full(3, np.nan)


def rigid_fit(source, target) -> Placement:
    """The rotation and translation taking points `source` (n, 3) closest to `target` (n, 3) (Kabsch);
    rows with NaN are left out."""
    a, b = np.asarray(source, float), np.asarray(target, float)
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    a, b = a[ok], b[ok]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((b - cb).T @ (a - ca))
    R = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return Placement(R, cb - R @ ca)


class Calibration(NamedTuple):
    units: list[UnitCalibration]
    covariances: list[np.ndarray]  # per unit (11, 11): alpha_x, alpha_y, x0, y0, s (px), w (rad), c (m)
    placements: list[Placement]  # the object's pose at each placement; the first is the given reference
    object_points: np.ndarray  # (n, 3) object frame, m: refined by the readings when distances are given
    rms_reprojection_px: float  # over every reading of every unit
    variance_factor: float  # the weighted residuals' sum of squares per degree of freedom, at least 1


def calibrate_units(object_points, pixels, reference: Placement, sigma_px, distances: Pairs | None = None,
                    sigma_distance_m: float | None = None, fixed=GAUGE) -> Calibration:
    """Every sensor unit, from the object (n, 3) in its frame (m, from `reconstruct_object`) stood at several
    placements and each unit's averaged readings pixels (units, placements, n, 2) px, NaN where unseen.

    The first placement is `reference`, whose pose in K_E the user knows (it defines K_E); the others need not
    be known. Each unit is first calibrated alone on the first placement (normalised DLT, `calibrate_unit`);
    the other placements are found by triangulating their vertices and fitting the object to them. Then one
    least-squares problem refines every unit's 11 parameters and the other placements' poses, minimising the
    reprojection errors over sigma_px (the readings' standard errors, px, broadcast to pixels.shape[:-1] or
    pixels.shape) and, if `distances` are given, also the object's free coordinates with the residuals of
    (3.2) over their standard deviation 2 d sigma_distance_m. Unit covariances are first-order, from the
    Jacobian of that weighted problem at the solution (w: the rotation error vector, R = exp([w]x) R), times
    the variance factor when the residuals exceed the stated noise (e.g. averaged readings' bias from
    whole-pixel windows, which averaging does not remove)."""
    obj = np.asarray(object_points, float)
    u = np.asarray(pixels, float)
    n_units, n_places, n_points = u.shape[:3]
    sigma = np.asarray(sigma_px, float)
    sigma = np.broadcast_to(sigma[..., None] if sigma.ndim == u.ndim - 1 else sigma, u.shape)
    placements = [reference]
    cameras = [calibrate_unit(reference.apply(obj), u[k, 0]).camera for k in range(n_units)]
    for place in range(1, n_places):
        triangulated = np.array([triangulate(cameras, u[:, place, i]) for i in range(n_points)])
        placements.append(rigid_fit(obj, triangulated))

    free = np.ones(obj.shape, bool)
    for vertex, axis in fixed:
        free[vertex, axis] = False
    refine_object = distances is not None
    pairs = np.array(list(distances), int).reshape(-1, 2) if refine_object else np.zeros((0, 2), int)
    measured = np.array(list(distances.values()), float) if refine_object else np.zeros(0)
    seen = np.all(np.isfinite(u), axis=-1)
    n_cam, n_pose = 11 * n_units, 6 * (n_places - 1)

    def unpack(v):
        cams = [_camera_parameters(v[11 * k:11 * k + 11], cameras[k].R) for k in range(n_units)]
        moves = v[n_cam:n_cam + n_pose].reshape(-1, 6)  # rotation vector (rad), shift (m) of each placement
        poses = [reference] + [Placement(Rotation.from_rotvec(m[:3]).as_matrix() @ p.R, p.t + m[3:])
                               for m, p in zip(moves, placements[1:])]
        points = obj.copy()
        if refine_object:
            points[free] = v[n_cam + n_pose:]
        return cams, poses, points

    def residual(v):
        cams, poses, points = unpack(v)
        world = [pose.apply(points) for pose in poses]
        reprojection = np.array([[cam.project(w) for w in world] for cam in cams])
        out = ((reprojection - u) / sigma)[seen].ravel()
        if refine_object:
            diff = points[pairs[:, 0]] - points[pairs[:, 1]]
            d2 = np.einsum("ij,ij->i", diff, diff)
            out = np.concatenate([out, (measured**2 - d2) / (2.0 * measured * sigma_distance_m)])
        return out

    start = np.concatenate([np.concatenate([_theta(c) for c in cameras]), np.zeros(n_pose),
                            obj[free] if refine_object else np.zeros(0)])
    fit = least_squares(residual, start, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12)
    cams, poses, points = unpack(fit.x)
    dof = fit.fun.size - fit.x.size
    variance_factor = max(1.0, 2.0 * fit.cost / dof) if dof > 0 else 1.0
    covariance = variance_factor * np.linalg.inv(fit.jac.T @ fit.jac)
    world = np.array([pose.apply(points) for pose in poses])
    errors = [np.sum((cam.project(world[seen[k]]) - u[k][seen[k]]) ** 2, axis=1) for k, cam in enumerate(cams)]
    units = [UnitCalibration(cam.K, cam.R, cam.c, float(np.sqrt(np.mean(e))), table_3_2(cam.K))
             for cam, e in zip(cams, errors)]
    return Calibration(units, [covariance[11 * k:11 * k + 11, 11 * k:11 * k + 11] for k in range(n_units)], poses,
                       points, float(np.sqrt(np.mean(np.concatenate(errors)))), variance_factor)


def rotation_error(R, R_true) -> float:
    """The angle (rad) of the rotation taking R_true to R."""
    return float(np.linalg.norm(Rotation.from_matrix(R @ R_true.T).as_rotvec()))


def parameter_sigmas(covariance) -> dict:
    """One standard deviation of a unit's calibration from its (11, 11) covariance (`Calibration`): Table 3.2's
    quantities (px; f_cm in cm), the rotation error vector (rad, camera frame) and c (m, K_E)."""
    cov = np.asarray(covariance, float)
    sd = np.sqrt(np.diag(cov))
    f_var = (cov[0, 0] + cov[1, 1] + 2.0 * cov[0, 1]) / 4.0
    return {"alpha_x": float(sd[0]), "alpha_y": float(sd[1]), "x0": float(sd[2]), "y0": float(sd[3]),
            "s": float(sd[4]), "f_cm": float(100.0 * np.sqrt(f_var) / PIXELS_PER_M),
            "rotation_rad": sd[5:8].tolist(), "c_m": sd[8:11].tolist()}

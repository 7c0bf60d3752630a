"""Waypoint switching of section 2.6: advance from waypoint i+1 to i+2 when the position condition
(2.92a) or (2.92b) holds together with the yaw condition (2.93). Compiled: the fleet's navigator runs them.

Yaw angles are continuous (not wrapped into [0, 2 pi)), as the thesis requires for (2.93).
"""

import math

import numpy as np
from numba import njit

_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's splitter for float64


@njit(cache=True)
def _split(x):
    t = x * _SPLIT
    hi = t - (t - x)
    return hi, x - hi


@njit(cache=True)
def _mul(x, y):
    """x y as a double-length (hi, lo), exactly (Dekker's mul12)."""
    xh, xl = _split(x)
    yh, yl = _split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def _fast_sum(a, b):
    """a + b as a double-length (hi, lo), exactly, for |a| >= |b|."""
    x = a + b
    return x, (a - x) + b


@njit(cache=True)
def distance(a, b):
    """||a - b|| (m) of two 3-vectors, bit for bit what CPython 3.11's math.dist returns (its vector_norm:
    lossless scaling, double-length squares and sum, one differential correction)."""
    d0, d1, d2 = abs(a[0] - b[0]), abs(a[1] - b[1]), abs(a[2] - b[2])
    top = max(d0, max(d1, d2))
    if math.isinf(top):
        return top
    if math.isnan(d0) or math.isnan(d1) or math.isnan(d2):
        return math.nan
    if top == 0.0:
        return top
    exponent = math.frexp(top)[1]
    if exponent < -1023:  # subnormal components: the plain formula (positions in a room never get here)
        return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    scale = math.ldexp(1.0, -exponent)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (d0, d1, d2):
        x *= scale
        hi, lo = _mul(x, x)
        csum, low = _fast_sum(csum, hi)
        frac1 += lo
        frac2 += low
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _mul(-h, h)
    csum, low = _fast_sum(csum, hi)
    frac1 += lo
    frac2 += low
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@njit(cache=True)
def _position_condition(position, target, previous, has_previous, radius, lam):
    to_target = distance(position, target)
    if to_target < radius:
        return True
    return has_previous and to_target < lam * distance(target, previous)


@njit(cache=True)
def advance_condition(position, yaw, target, target_yaw, previous, has_previous, radius, lam, yaw_tolerance):
    """(2.92) and (2.93); previous: the waypoint before the target, used only when has_previous."""
    return (_position_condition(position, target, previous, has_previous, radius, lam)
            and abs(target_yaw - yaw) < yaw_tolerance)


def position_condition(position, target, previous, radius: float, lam: float) -> bool:
    """(2.92a) ||xi_d^(i+1) - xi|| < radius  or  (2.92b) ||xi_d^(i+1) - xi|| < lam ||xi_d^(i+1) - xi_d^(i)||."""
    return bool(_position_condition(np.asarray(position, float), np.asarray(target, float),
                                    np.zeros(3) if previous is None else np.asarray(previous, float),
                                    previous is not None, radius, lam))


def yaw_condition(yaw: float, target_yaw: float, tolerance: float) -> bool:
    """(2.93) |Psi_d^(i+1) - Psi| < tolerance."""
    return abs(target_yaw - yaw) < tolerance


def may_advance(position, yaw, target, target_yaw, previous, radius, lam, yaw_tolerance) -> bool:
    return position_condition(position, target, previous, radius, lam) and yaw_condition(yaw, target_yaw, yaw_tolerance)

"""Small dense linear algebra in explicit loops, for compiled kernels that call it once per vehicle: numba's
BLAS/LAPACK wrappers cost about a microsecond a call on matrices of 4 to 12 rows (checks, copies, workspace),
more than the arithmetic. Every function works in place on the caller's scratch and allocates nothing.

Failures are raised as numba's np.linalg does (a non-finite input, an exactly singular matrix), so a caller's
handling of LinAlgError stays the same.
"""

import math

from numba import njit


@njit(cache=True)
def solve_in_place(A, b, n):
    """b[:n] = A[:n, :n]^-1 b[:n] by Gaussian elimination with partial pivoting (LAPACK's gesv algorithm); A
    is overwritten by its LU factors. Raises ValueError for a non-finite input or an exactly zero pivot."""
    for i in range(n):
        if not math.isfinite(b[i]):
            raise ValueError("non-finite right-hand side")
        for j in range(n):
            if not math.isfinite(A[i, j]):
                raise ValueError("non-finite matrix")
    for col in range(n):
        pivot, largest = col, abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > largest:
                pivot, largest = r, abs(A[r, col])
        if largest == 0.0:
            raise ValueError("singular matrix")
        if pivot != col:
            for j in range(col, n):
                A[col, j], A[pivot, j] = A[pivot, j], A[col, j]
            b[col], b[pivot] = b[pivot], b[col]
        inverse = 1.0 / A[col, col]
        for r in range(col + 1, n):
            f = A[r, col] * inverse
            if f != 0.0:
                for j in range(col + 1, n):
                    A[r, j] -= f * A[col, j]
                b[r] -= f * b[col]
    for i in range(n - 1, -1, -1):
        total = b[i]
        for j in range(i + 1, n):
            total -= A[i, j] * b[j]
        b[i] = total / A[i, i]


@njit(cache=True)
def top_eigenvector(K, V, out):
    """The unit eigenvector (into out (n,)) of the largest eigenvalue of the symmetric K (n, n), by cyclic
    Jacobi rotations until the off-diagonal part is below 1e-32 of the diagonal's (squared norms); K is
    overwritten (its eigenvalues on the diagonal), V (n, n) scratch (the eigenvectors as columns). Raises
    ValueError for a non-finite K."""
    n = len(K)
    for i in range(n):
        for j in range(n):
            if not math.isfinite(K[i, j]):
                raise ValueError("non-finite matrix")
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(50):
        off, diagonal = 0.0, 0.0
        for p in range(n):
            diagonal += K[p, p] * K[p, p]
            for q in range(p + 1, n):
                off += K[p, q] * K[p, q]
        if off <= 1e-32 * diagonal or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                if K[p, q] == 0.0:
                    continue
                theta = (K[q, q] - K[p, p]) / (2.0 * K[p, q])
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for r in range(n):  # K <- K G, then G^T K: columns, then rows p and q
                    kp, kq = K[r, p], K[r, q]
                    K[r, p], K[r, q] = c * kp - s * kq, s * kp + c * kq
                for r in range(n):
                    kp, kq = K[p, r], K[q, r]
                    K[p, r], K[q, r] = c * kp - s * kq, s * kp + c * kq
                    vp, vq = V[r, p], V[r, q]
                    V[r, p], V[r, q] = c * vp - s * vq, s * vp + c * vq
    best = 0
    for i in range(1, n):
        if K[i, i] > K[best, best]:
            best = i
    for i in range(n):
        out[i] = V[i, best]


@njit(cache=True)
def spd_inverse(A, out) -> bool:
    """out = A^-1 of the symmetric positive definite A (n, n) by Cholesky (out holds the factor meanwhile);
    False (out undefined) if A is not numerically positive definite or its determinant is below 1e-300."""
    n = len(A)
    det = 1.0
    for j in range(n):
        for i in range(j, n):
            total = A[i, j]
            for k in range(j):
                total -= out[i, k] * out[j, k]
            if i == j:
                if not total > 0.0:
                    return False
                det *= total
                out[j, j] = math.sqrt(total)
            else:
                out[i, j] = total / out[j, j]
    if det < 1e-300:
        return False
    for j in range(n):  # L^-1 in the lower triangle, in place
        out[j, j] = 1.0 / out[j, j]
        for i in range(j + 1, n):
            total = 0.0
            for k in range(j, i):
                total -= out[i, k] * out[k, j]
            out[i, j] = total / out[i, i]
    for i in range(n):  # A^-1 = L^-T L^-1, upper triangle first, then mirrored
        for j in range(i, n):
            total = 0.0
            for k in range(j, n):
                total += out[k, i] * out[k, j]
            out[i, j] = total
    for i in range(n):
        for j in range(i + 1, n):
            out[j, i] = out[i, j]
    return True

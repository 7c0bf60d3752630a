"""Maximum clique search of Table 4.3: MaxCliqueDyn (Konc and Janezic 2007) with route length as a tie-break.

Compiled, on bitsets (rows of uint64 words). Vertices are candidate routes; the search expands vertices from
the end of its ordered, coloured candidate list, so among vertices of equal degree the longer route is placed
first and the shortest route is tried first (the thesis's "shortest routes are checked as early as possible").
Limits: a node budget (deterministic), the total time after the first candidate clique and the idle time since
the last better one (4.4.4); a limited search returns the best clique found so far.
"""

import math
import time
from dataclasses import dataclass

import numba
import numpy as np

#: MaxCliqueDyn's T_limit: re-sort by degree while this level's share of all steps is below it.
DYNAMIC_STEP_FRACTION = 0.025
#: How many search nodes pass between two looks at the clock.
_CLOCK_EVERY = 256


@dataclass(frozen=True)
class CliqueResult:
    """A clique (vertex indices, in the order found), the search nodes spent and whether a limit stopped it."""

    vertices: np.ndarray
    nodes: int
    limited: bool


def bitset_from_dense(adjacency: np.ndarray) -> np.ndarray:
    """Pack a symmetric boolean adjacency (n x n, no self loops) into rows of uint64 words."""
    n = adjacency.shape[0]
    words = max(1, (n + 63) // 64)
    padded = np.zeros((n, words * 64), dtype=bool)
    padded[:, :n] = adjacency
    return np.packbits(padded, axis=1, bitorder="little").view("<u8").astype(np.uint64)


@numba.njit(cache=True)
def _has(bits, v):
    return (bits[v >> 6] >> np.uint64(v & 63)) & np.uint64(1)


@numba.njit(cache=True)
def _popcount(x):
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (x * np.uint64(0x0101010101010101)) >> np.uint64(56)


@numba.njit(cache=True)
def _now():
    with numba.objmode(t="float64"):
        t = time.perf_counter()
    return t


@numba.njit(cache=True)
def _order_by_degree(verts, count, adj, lengths, scratch_bits, out):
    """Write verts[:count] into out sorted by degree within them, descending; equal degrees longer first."""
    words = adj.shape[1]
    scratch_bits[:] = 0
    for i in range(count):
        v = verts[i]
        scratch_bits[v >> 6] |= np.uint64(1) << np.uint64(v & 63)
    keys = np.empty(count)
    for i in range(count):
        v = verts[i]
        deg = 0
        for w in range(words):
            deg += _popcount(adj[v, w] & scratch_bits[w])
        # Descending degree, then descending length: both as one ascending key.
        keys[i] = -(deg * 1.0e6 + lengths[v])
    order = np.argsort(keys, kind="mergesort")
    for i in range(count):
        out[i] = verts[order[i]]


@numba.njit(cache=True)
def _colour_sort(verts, count, adj, kmin, class_bits, class_members, class_sizes, out_v, out_c):
    """Tomita's colour sort with MaxCliqueDyn's kmin: vertices of colour < kmin keep their order in front."""
    words = adj.shape[1]
    maxno = 0
    class_bits[0, :] = 0
    class_sizes[0] = 0
    j = 0
    for i in range(count):
        p = verts[i]
        k = 0
        while True:
            if k > maxno:
                break
            hit = False
            for w in range(words):
                if adj[p, w] & class_bits[k, w]:
                    hit = True
                    break
            if not hit:
                break
            k += 1
        if k > maxno:
            maxno = k
            class_bits[k, :] = 0
            class_sizes[k] = 0
        class_bits[k, p >> 6] |= np.uint64(1) << np.uint64(p & 63)
        class_members[k, class_sizes[k]] = p
        class_sizes[k] += 1
        if k + 1 < kmin:
            out_v[j] = p
            out_c[j] = 0
            j += 1
    start_k = max(kmin - 1, 0)
    for k in range(start_k, maxno + 1):
        for m in range(class_sizes[k]):
            out_v[j] = class_members[k, m]
            out_c[j] = k + 1
            j += 1
    return j


@numba.njit(cache=True)
def _cap_by_groups(out_v, out_c, count, groups, seen, stamp):
    """Lower each bound to the number of distinct groups among the vertices up to it (a clique holds at most
    one vertex per group: one route per start, one per target)."""
    for g in range(groups.shape[0]):
        stamp[g] += 1
        distinct = 0
        for i in range(count):
            label = groups[g, out_v[i]]
            if seen[g, label] != stamp[g]:
                seen[g, label] = stamp[g]
                distinct += 1
            if out_c[i] > distinct:
                out_c[i] = distinct


@numba.njit(cache=True)
def _max_clique(adj, lengths, groups, node_budget, total_s, idle_s):
    n = adj.shape[0]
    words = adj.shape[1]
    depth = n + 1
    r_v = np.empty((depth, n), dtype=np.int64)
    r_c = np.empty((depth, n), dtype=np.int64)
    r_len = np.zeros(depth, dtype=np.int64)
    steps = np.zeros(depth, dtype=np.int64)
    steps_old = np.zeros(depth, dtype=np.int64)
    class_bits = np.zeros((n + 1, words), dtype=np.uint64)
    class_members = np.empty((n + 1, n), dtype=np.int64)
    class_sizes = np.zeros(n + 1, dtype=np.int64)
    scratch_bits = np.zeros(words, dtype=np.uint64)
    candidate = np.empty(n, dtype=np.int64)
    sorted_candidate = np.empty(n, dtype=np.int64)
    q = np.empty(n, dtype=np.int64)
    best = np.empty(n, dtype=np.int64)
    q_size = 0
    best_size = 0
    all_steps = 1
    nodes = 0
    limited = False
    t_first = 0.0
    t_last = 0.0
    seen = np.zeros((groups.shape[0], n + 1), dtype=np.int64)
    stamp = np.zeros(groups.shape[0], dtype=np.int64)

    for i in range(n):
        candidate[i] = i
    _order_by_degree(candidate, n, adj, lengths, scratch_bits, sorted_candidate)
    r_len[0] = _colour_sort(sorted_candidate, n, adj, 1, class_bits, class_members, class_sizes, r_v[0], r_c[0])
    _cap_by_groups(r_v[0], r_c[0], r_len[0], groups, seen, stamp)
    level = 0
    while level >= 0:
        if r_len[level] == 0 or q_size + r_c[level, r_len[level] - 1] <= best_size:
            r_len[level] = 0
            level -= 1
            if level >= 0:
                q_size -= 1
            continue
        nodes += 1
        if nodes > node_budget:
            limited = True
            break
        if best_size > 0 and nodes % _CLOCK_EVERY == 0:
            now = _now()
            if now - t_first > total_s or now - t_last > idle_s:
                limited = True
                break
        r_len[level] -= 1
        p = r_v[level, r_len[level]]
        q[q_size] = p
        q_size += 1
        count = 0
        for i in range(r_len[level]):
            v = r_v[level, i]
            if _has(adj[p], v):
                candidate[count] = v
                count += 1
        if count > 0:
            nxt = level + 1
            steps[nxt] = steps[nxt] + steps[level] - steps_old[nxt]
            steps_old[nxt] = steps[level]
            if steps[nxt] / all_steps < DYNAMIC_STEP_FRACTION:
                _order_by_degree(candidate, count, adj, lengths, scratch_bits, sorted_candidate)
            else:
                sorted_candidate[:count] = candidate[:count]
            kmin = best_size - q_size + 1
            r_len[nxt] = _colour_sort(sorted_candidate, count, adj, kmin, class_bits, class_members, class_sizes,
                                      r_v[nxt], r_c[nxt])
            _cap_by_groups(r_v[nxt], r_c[nxt], r_len[nxt], groups, seen, stamp)
            steps[nxt] += 1
            all_steps += 1
            level = nxt
        else:
            if q_size > best_size:
                best_size = q_size
                best[:q_size] = q[:q_size]
                t_last = _now()
                if t_first == 0.0:
                    t_first = t_last
            q_size -= 1
    return best[:best_size].copy(), nodes, limited


def max_clique(adjacency_bits: np.ndarray, lengths: np.ndarray, groups: np.ndarray | None = None,
               node_budget: int = 1_000_000, total_s: float = math.inf, idle_s: float = math.inf) -> CliqueResult:
    """The largest clique found in the graph of adjacency_bits (from `bitset_from_dense`).

    lengths (m) break ties towards short routes. groups (g x n, labels 0..n) may name independent sets, such as
    the routes of one start: a clique holds at most one vertex of each label of each row, which tightens the
    colour bound. node_budget bounds the search nodes; total_s (s) bounds the time after the first candidate
    clique, idle_s (s) the time since the last better one (4.4.4).
    """
    n = adjacency_bits.shape[0]
    if n == 0:
        return CliqueResult(np.empty(0, dtype=np.int64), 0, False)
    if groups is None:
        groups = np.zeros((0, n), dtype=np.int64)
    vertices, nodes, limited = _max_clique(adjacency_bits, np.asarray(lengths, dtype=np.float64),
                                           np.asarray(groups, dtype=np.int64), int(node_budget), float(total_s),
                                           float(idle_s))
    return CliqueResult(vertices, int(nodes), bool(limited))

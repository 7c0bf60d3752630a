"""The clique search of Table 4.3 against networkx, its tie-break, its limits; the preselection of 4.4.4."""

import networkx as nx
import numpy as np
import pytest

from formation.clique import bitset_from_dense, max_clique
from formation.routes import spread_ranks


def _random_graph(rng, n, p):
    upper = np.triu(rng.random((n, n)) < p, 1)
    return upper | upper.T


def _is_clique(adjacency, vertices):
    return all(adjacency[a, b] for a in vertices for b in vertices if a != b)


def test_bitsets_hold_the_dense_adjacency():
    rng = np.random.default_rng(0)
    adjacency = _random_graph(rng, 130, 0.5)
    bits = bitset_from_dense(adjacency)
    assert bits.shape == (130, 3) and bits.dtype == np.uint64
    for v in (0, 63, 64, 129):
        for w in range(130):
            assert bool((int(bits[v, w >> 6]) >> (w & 63)) & 1) == adjacency[v, w]


def test_clique_size_equals_networkx_on_random_graphs():
    rng = np.random.default_rng(1)
    for _ in range(30):
        n = int(rng.integers(30, 90))
        p = float(rng.uniform(0.3, 0.75))
        adjacency = _random_graph(rng, n, p)
        result = max_clique(bitset_from_dense(adjacency), rng.random(n))
        assert not result.limited
        assert _is_clique(adjacency, result.vertices)
        exact, _ = nx.max_weight_clique(nx.from_numpy_array(adjacency.astype(np.uint8)), weight=None)
        assert len(result.vertices) == len(exact)


def test_groups_of_independent_vertices_keep_the_size_and_prune():
    """Routes of one start (or to one target) are never adjacent; the group bound must not lose cliques."""
    rng = np.random.default_rng(2)
    for _ in range(10):
        starts, per_start = 12, 4
        n = starts * per_start
        start_of = np.repeat(np.arange(starts), per_start)
        target_of = rng.integers(0, starts, n)
        adjacency = _random_graph(rng, n, 0.8)
        adjacency &= (start_of[:, None] != start_of[None, :]) & (target_of[:, None] != target_of[None, :])
        bits = bitset_from_dense(adjacency)
        plain = max_clique(bits, np.ones(n))
        grouped = max_clique(bits, np.ones(n), np.vstack([start_of, target_of]))
        assert len(grouped.vertices) == len(plain.vertices)
        assert grouped.nodes <= plain.nodes
        assert _is_clique(adjacency, grouped.vertices)


def test_shortest_routes_win_ties():
    # Two disjoint triangles and a square of equal-size alternatives: the shorter routes are taken.
    adjacency = np.zeros((10, 10), dtype=bool)
    for group in ((0, 1, 2), (3, 4, 5), (6, 7, 8)):
        for a in group:
            for b in group:
                adjacency[a, b] = a != b
    adjacency[9, 0] = adjacency[0, 9] = True
    for short in ((0, 1, 2), (3, 4, 5), (6, 7, 8)):
        lengths = np.full(10, 5.0)
        lengths[list(short)] = 1.0
        found = max_clique(bitset_from_dense(adjacency), lengths).vertices
        assert sorted(found.tolist()) == list(short)


def test_node_budget_is_deterministic_and_time_limits_return_the_best_so_far():
    rng = np.random.default_rng(3)
    adjacency = _random_graph(rng, 150, 0.8)
    bits = bitset_from_dense(adjacency)
    lengths = rng.random(150)
    first = max_clique(bits, lengths, node_budget=300)
    again = max_clique(bits, lengths, node_budget=300)
    assert first.limited and first.nodes == 301
    assert np.array_equal(first.vertices, again.vertices)
    assert len(first.vertices) >= 5 and _is_clique(adjacency, first.vertices)
    idle = max_clique(bits, lengths, idle_s=0.0)
    total = max_clique(bits, lengths, total_s=0.0)
    for result in (idle, total):
        assert result.limited and len(result.vertices) >= 5 and _is_clique(adjacency, result.vertices)


def test_empty_and_edgeless_graphs():
    assert len(max_clique(np.zeros((0, 1), dtype=np.uint64), np.zeros(0)).vertices) == 0
    single = max_clique(bitset_from_dense(np.zeros((4, 4), dtype=bool)), np.array([3.0, 1.0, 2.0, 4.0]))
    assert single.vertices.tolist() == [1]


@pytest.mark.parametrize("available, keep, ranks", [(5, 3, [0, 2, 4]), (3, 5, [0, 1, 2]), (9, 5, [0, 2, 4, 6, 8]),
                                                    (10, 5, [0, 2, 5, 7, 9]), (4, 1, [0])])
def test_preselection_spreads_the_ranks(available, keep, ranks):
    assert spread_ranks(available, keep).tolist() == ranks

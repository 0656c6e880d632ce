"""sdprep.vectors.maptr.simple_paths walks the lane graph as networkx's all_simple_paths does (MapTRv2)."""

from __future__ import annotations

import networkx as nx
from hypothesis import given, settings
from hypothesis import strategies as st

from sdprep.vectors.maptr import simple_paths


def networkx_paths(edges: list[tuple[int, int]]) -> list[list[int]]:
    """MapTRv2's union_centerline: a DiGraph of the edges, all simple paths from each root to the leaves."""
    graph = nx.DiGraph()
    for u, v in edges:
        graph.add_edge(u, v)
    roots = (v for v, d in graph.in_degree() if d == 0)
    leaves = [v for v, d in graph.out_degree() if d == 0]
    out: list[list[int]] = []
    for root in roots:
        out.extend(nx.all_simple_paths(graph, root, leaves))
    return out


# small node sets make junctions, cycles, self-loops and repeated edges likely
EDGES = st.lists(st.tuples(st.integers(0, 11), st.integers(0, 11)), max_size=40)


@settings(max_examples=400, deadline=None)
@given(EDGES)
def test_same_paths_in_the_same_order_as_networkx(edges: list[tuple[int, int]]) -> None:
    assert simple_paths(edges) == networkx_paths(edges)


def test_a_junction_graph() -> None:
    # two lanes merge into a chain that splits in two; a loop hangs off the chain; a self-loop on a leaf's way
    edges = [(0, 1), (1, 2), (5, 2), (2, 3), (3, 3), (3, 4), (4, 6), (4, 7), (7, 8), (8, 3), (6, 9)]
    assert simple_paths(edges) == networkx_paths(edges)
    assert simple_paths(edges) == [[0, 1, 2, 3, 4, 6, 9], [5, 2, 3, 4, 6, 9]]

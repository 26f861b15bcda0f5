"""Connected components of a graph given by its edges: detections that start one track
together, and the clusters of tracks and detections that JPDA treats jointly.

Components are labelled in the order of their lowest node (scipy's `connected_components`
labelling). Small graphs are joined by union-find, compiled, which costs less than setting
up a sparse matrix; large ones go to scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from bridge.jit import kernel

SMALL_EDGES = 64


def components(n: int, i: np.ndarray, j: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of n nodes joined by edges (i, j): (count, label per node)."""
    if i.size == 0:
        return n, np.arange(n)
    if i.size > SMALL_EDGES:
        graph = coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
        return connected_components(graph, directed=False)
    return union_find(n, i, j)


@kernel
def union_find(n, i, j):
    """`components` by union-find (path halving, the lower root kept), compiled: its small
    graphs, and JPDA's clusters of any size (from inside its compiled marginals)."""
    parent = np.arange(n)
    for e in range(len(i)):
        a, b = _root(parent, i[e]), _root(parent, j[e])
        if a != b:
            parent[max(a, b)] = min(a, b)
    first = np.full(n, -1)  # per root, its component's label
    label = np.empty(n, np.int64)
    count = 0
    for a in range(n):
        r = _root(parent, a)
        if first[r] < 0:
            first[r] = count
            count += 1
        label[a] = first[r]
    return count, label


@kernel(inline="always")
def _root(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a

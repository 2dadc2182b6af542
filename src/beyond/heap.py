"""A 4-ary min-heap on preallocated parallel arrays (keys float64, nodes int), for numba kernels.

Shared by the geodesic fields (sim.navigation), the oracle's search and the map A* (planning):
half the depth of a binary heap, so fewer mispredicted branches per pop, which dominate these
grid searches. ``n`` is the current size; callers keep it and grow the arrays with ``heap_grow``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def heap_push(keys, nodes, n, key, node):
    """Inserts (key, node) into the heap of size n (the arrays must have room for n + 1)."""
    i = n
    while i > 0:
        p = (i - 1) >> 2
        if keys[p] <= key:
            break
        keys[i] = keys[p]
        nodes[i] = nodes[p]
        i = p
    keys[i] = key
    nodes[i] = node


@njit(cache=True, inline="always")
def heap_pop(keys, nodes, n):
    """Removes the minimum of the heap of size n > 0 and returns (key, node)."""
    key = keys[0]
    node = nodes[0]
    n -= 1
    lk = keys[n]
    ln = nodes[n]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= n:
            break
        m = c
        mk = keys[c]
        e = min(c + 4, n)
        for j in range(c + 1, e):
            kj = keys[j]
            if kj < mk:
                mk = kj
                m = j
        if mk >= lk:
            break
        keys[i] = mk
        nodes[i] = nodes[m]
        i = m
    if n > 0:
        keys[i] = lk
        nodes[i] = ln
    return key, node


@njit(cache=True)
def heap_grow(keys, nodes):
    """The arrays doubled in size (contents kept)."""
    nk = np.empty(keys.shape[0] * 2, dtype=keys.dtype)
    nn = np.empty(nodes.shape[0] * 2, dtype=nodes.dtype)
    nk[: keys.shape[0]] = keys
    nn[: nodes.shape[0]] = nodes
    return nk, nn


@njit(cache=True, inline="always")
def heap_push_grow(keys, nodes, n, key, node):
    """``heap_push`` that first doubles full arrays; returns the (possibly new) arrays."""
    if n == keys.shape[0]:
        keys, nodes = heap_grow(keys, nodes)
    heap_push(keys, nodes, n, key, node)
    return keys, nodes

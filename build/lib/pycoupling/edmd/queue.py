"""The event queue: an indexed binary min-heap with one entry per grain.

Each grain holds exactly one pending event (its earliest predicted one), so
the heap has a fixed size N and an update is a sift from the grain's known
position.  The queue knows times and grain indices only, never physics.
heap[k] is the grain at heap slot k, pos[i] the slot of grain i, key[i] the
time of grain i's event (infinite for none).
"""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def heap_build(key, heap, pos):
    n = len(key)
    order = np.argsort(key)
    for k in range(n):
        heap[k] = order[k]
        pos[order[k]] = k


@numba.njit(cache=True)
def heap_update(key, heap, pos, i):
    """Restore the heap after key[i] changed (up or down)."""
    n = len(heap)
    k = pos[i]
    t = key[i]
    # sift up
    while k > 0:
        parent = (k - 1) >> 1
        p = heap[parent]
        if key[p] <= t:
            break
        heap[k] = p
        pos[p] = k
        k = parent
    # sift down
    while True:
        child = 2 * k + 1
        if child >= n:
            break
        c = heap[child]
        if child + 1 < n:
            c2 = heap[child + 1]
            if key[c2] < key[c]:
                child += 1
                c = c2
        if key[c] >= t:
            break
        heap[k] = c
        pos[c] = k
        k = child
    heap[k] = i
    pos[i] = k


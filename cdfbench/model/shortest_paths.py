"""Shortest collision-free paths for a point among circles: a visibility graph and Dijkstra.

A success rate says nothing of a scene nobody could solve, and SPL (Anderson et al. 2018)
needs the shortest path, not the straight line. Each circle, grown by ``margin``, is
replaced by the regular polygon of :data:`SIDES` sides drawn around it; the polygons'
corners and the target are the graph's nodes, two nodes are joined where the segment
between them keeps outside every grown circle, and ``scipy.sparse.csgraph.dijkstra`` gives
each corner's distance to the target. A start's shortest path is then the least
``|start - node| + distance(node)`` over the nodes it sees.

Every polygon lies outside its circle and inside the circle 1/cos(pi / SIDES) (0.48%)
larger, so the length is never below the exact shortest path around the grown circles and
never above the exact one around those larger circles. A corner that falls inside a
neighbouring circle is dropped, so a gap narrower than about 0.5% of a radius can be
missed: the length then goes around it (longer than the exact one), or is ``inf`` if no
other way exists, where a point could still squeeze through. The study's circles keep 0.2
apart; the scene classes' Poisson forests may leave such a gap (decision V5).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SIDES = 32  # corners per circle
TOUCH = 1e-9  # relative slack: a polygon's edge touches its circle at the edge's middle


def segment_distances(p: np.ndarray, q: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(P, C) distances from each centre to each segment p_i q_i (p, q: (P, 2))."""
    d = q - p  # (P, 2)
    length2 = np.einsum("pi,pi->p", d, d)
    rel = centres[None, :, :] - p[:, None, :]  # (P, C, 2)
    t = np.einsum("pci,pi->pc", rel, d) / np.where(length2 > 0.0, length2, 1.0)[:, None]
    t = np.clip(t, 0.0, 1.0)
    closest = p[:, None, :] + t[..., None] * d[:, None, :]
    return np.linalg.norm(closest - centres[None, :, :], axis=-1)


def clear_numpy(p, q, centres, radii) -> np.ndarray:
    """Whether each segment p_i q_i keeps outside every circle (touching allowed): the
    reference :func:`_clear` is tested against, bit for bit."""
    if not len(centres):
        return np.ones(len(p), dtype=bool)
    return np.all(segment_distances(p, q, centres) >= radii * (1.0 - TOUCH), axis=1)


def _clear(p, q, centres, radii) -> np.ndarray:
    """As :func:`clear_numpy`, compiled (:func:`_segment_clear`): the graph of a 30-circle
    forest tests 10^7 segment-circle pairs, which numpy's (P, C, 2) temporaries took 0.17 s
    for, in every planner's reset and every scene's features."""
    limits = np.asarray(radii, dtype=float).reshape(-1) * (1.0 - TOUCH)
    p, q = (np.ascontiguousarray(a, dtype=float).reshape(-1, 2) for a in (p, q))
    return _clear_all(p, q, np.ascontiguousarray(centres, dtype=float).reshape(-1, 2), limits)


@njit(cache=True)
def _segment_clear(px, py, qx, qy, centres, limits) -> bool:
    """segment_distances' arithmetic in its order, circle by circle, stopping at the first
    that blocks. A circle whose box misses the segment's box by more than its limit cannot
    block and is skipped, with a slack of 1e-9 of the coordinates' size, far beyond the
    rounding of the distance; nothing is skipped for a segment that is not finite."""
    dx, dy = qx - px, qy - py
    length2 = dx * dx + dy * dy
    scale = length2 if length2 > 0.0 else 1.0
    low_x, high_x, low_y, high_y = min(px, qx), max(px, qx), min(py, qy), max(py, qy)
    size = abs(px) + abs(py) + abs(qx) + abs(qy)
    prune = math.isfinite(size)
    for c in range(centres.shape[0]):
        cx, cy = centres[c, 0], centres[c, 1]
        reach = limits[c] + 1e-9 * (limits[c] + size + abs(cx) + abs(cy)) + 1e-12
        if prune and (cx + reach < low_x or cx - reach > high_x or cy + reach < low_y
                      or cy - reach > high_y):  # fmt: skip
            continue
        t = ((cx - px) * dx + (cy - py) * dy) / scale
        t = min(max(t, 0.0), 1.0)
        ex, ey = px + t * dx - cx, py + t * dy - cy
        if not math.sqrt(ex * ex + ey * ey) >= limits[c]:
            return False
    return True


@njit(cache=True)
def _clear_all(p, q, centres, limits):
    out = np.empty(p.shape[0], dtype=np.bool_)
    for s in range(p.shape[0]):
        out[s] = _segment_clear(p[s, 0], p[s, 1], q[s, 0], q[s, 1], centres, limits)
    return out


@njit(cache=True)
def _visible_pairs(nodes, centres, limits):
    """(i, j), i < j, of the node pairs whose segment is clear, in np.triu_indices' order."""
    count = nodes.shape[0]
    i_out = np.empty(count * (count - 1) // 2, dtype=np.int64)
    j_out = np.empty_like(i_out)
    found = 0
    for i in range(count):
        for j in range(i + 1, count):
            if _segment_clear(nodes[i, 0], nodes[i, 1], nodes[j, 0], nodes[j, 1], centres,
                              limits):  # fmt: skip
                i_out[found], j_out[found] = i, j
                found += 1
    return i_out[:found], j_out[:found]


class VisibilityGraph:
    """The corners of the polygons around the grown circles, the target, and each node's
    shortest distance to the target (``inf``: walled off)."""

    def __init__(self, centres, radii, target, margin: float = 0.0):
        from scipy.sparse import csr_array
        from scipy.sparse.csgraph import dijkstra

        self.centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=float).reshape(-1) + margin
        self.target = np.asarray(target, dtype=float).reshape(2)
        angles = 2.0 * math.pi * np.arange(SIDES) / SIDES
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) / math.cos(math.pi / SIDES)
        corners = (self.centres[:, None, :] + self.radii[:, None, None] * ring).reshape(-1, 2)
        if len(corners):  # a corner inside another grown circle is no waypoint
            gaps = np.linalg.norm(corners[:, None, :] - self.centres[None, :, :], axis=-1)
            corners = corners[np.all(gaps >= self.radii * (1.0 - TOUCH), axis=1)]
        self.nodes = np.vstack([corners, self.target])
        count = len(self.nodes)
        i, j = _visible_pairs(self.nodes, self.centres.copy(), self.radii * (1.0 - TOUCH))
        weights = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=1)
        graph = csr_array((weights, (i, j)), shape=(count, count))
        self.to_go = dijkstra(graph, directed=False, indices=count - 1)

    def lengths(self, starts) -> np.ndarray:
        """The shortest path length from each start (S, 2) to the target; ``inf`` where
        none is found."""
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        out = np.full(len(starts), np.inf)
        for s, start in enumerate(starts):
            ends = np.repeat(start[None, :], len(self.nodes), axis=0)
            seen = _clear(ends, self.nodes, self.centres, self.radii)
            if seen.any():
                reach = np.linalg.norm(self.nodes[seen] - start, axis=1) + self.to_go[seen]
                out[s] = float(reach.min())
        return out


def shortest_path_lengths(starts, centres, radii, target, margin: float = 0.0) -> np.ndarray:
    """The shortest path length from each start to ``target`` among the circles
    (``centres``, ``radii``) grown by ``margin``: see the module docstring."""
    return VisibilityGraph(centres, radii, target, margin).lengths(starts)

"""The pose graph G as a sparse matrix: shortest paths for docking and evaluation.

The hot path (POMCP) reads ``next_pose`` directly; this module is for Dijkstra/BFS
(scipy.sparse.csgraph) and for a networkx view used in analysis.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

#: recent graphs' adjacency matrices and single-source Dijkstra results, keyed by the
#: content of ``next_pose`` (a docking plan asks for the same start twice: reachability
#: of the destination, then the path; building the sparse matrix cost as much as the search)
_ADJ: OrderedDict = OrderedDict()
_FROM: OrderedDict = OrderedDict()
_ADJ_SIZE, _FROM_SIZE = 8, 32


def dijkstra(*args, **kwargs):
    """scipy's Dijkstra, imported on first use (importing scipy.sparse takes ~0.3 s, and
    the docking plugins import this module when they register)."""
    from scipy.sparse.csgraph import dijkstra as _dijkstra

    return _dijkstra(*args, **kwargs)


def _digest(next_pose: np.ndarray) -> bytes:
    a = np.ascontiguousarray(next_pose)
    return hashlib.blake2b(a.tobytes() + repr((a.shape, a.dtype.str)).encode(), digest_size=16).digest()


def _remember(cache: OrderedDict, size: int, key, value):
    cache[key] = value
    while len(cache) > size:
        cache.popitem(last=False)
    return value


def adjacency(next_pose: np.ndarray) -> "sp.csr_matrix":
    """Unit-weight directed adjacency i → next_pose[i, a] (self-loops and −1 dropped).

    The same matrix object is returned for a graph seen recently: do not modify it."""
    key = _digest(next_pose)
    hit = _ADJ.get(key)
    if hit is not None:
        _ADJ.move_to_end(key)
        return hit
    return _remember(_ADJ, _ADJ_SIZE, key, _adjacency(next_pose))


def _adjacency(next_pose: np.ndarray) -> "sp.csr_matrix":
    import scipy.sparse as sp

    n = next_pose.shape[0]
    src = np.repeat(np.arange(n), next_pose.shape[1])
    dst = next_pose.reshape(-1)
    keep = (dst >= 0) & (dst != src)
    m = sp.csr_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(n, n))
    m.data[:] = 1.0  # duplicate edges (two actions to one pose) summed: reset to 1
    return m


def distances_to(next_pose: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Moves from every pose to the nearest goal pose; −1 where no goal is reachable."""
    goals = np.asarray(goals, dtype=np.int64).reshape(-1)
    if goals.size == 0:
        return np.full(next_pose.shape[0], -1, dtype=np.int64)
    rev = adjacency(next_pose).T.tocsr()
    d = dijkstra(rev, directed=True, indices=goals, unweighted=True, min_only=True)
    out = np.where(np.isfinite(d), d, -1).astype(np.int64)
    return out


def _from(next_pose: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
    """(distances, predecessors) of an unweighted Dijkstra from ``start`` (read-only arrays)."""
    key = (_digest(next_pose), int(start))
    hit = _FROM.get(key)
    if hit is not None:
        _FROM.move_to_end(key)
        return hit
    d, pred = dijkstra(adjacency(next_pose), directed=True, indices=int(start), unweighted=True,
                       return_predecessors=True)
    d.flags.writeable = False
    pred.flags.writeable = False
    return _remember(_FROM, _FROM_SIZE, key, (d, pred))


def distances_from(next_pose: np.ndarray, start: int) -> np.ndarray:
    """Moves from ``start`` to every pose; −1 where unreachable."""
    d, _ = _from(next_pose, start)
    return np.where(np.isfinite(d), d, -1).astype(np.int64)


def shortest_actions(next_pose: np.ndarray, start: int, goals: np.ndarray) -> list[int] | None:
    """Action indices of a shortest path (Dijkstra on G) from ``start`` to the nearest goal.

    ``None`` when no goal is reachable; ``[]`` when ``start`` is a goal.
    """
    goals = np.asarray(goals, dtype=np.int64).reshape(-1)
    if goals.size == 0:
        return None
    if start in set(goals.tolist()):
        return []
    d, pred = _from(next_pose, start)
    dg = d[goals]
    if not np.isfinite(dg).any():
        return None
    goal = int(goals[np.argmin(dg)])
    path = [goal]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    path.reverse()
    actions = []
    for a_pose, b_pose in zip(path[:-1], path[1:]):
        actions.append(int(np.flatnonzero(next_pose[a_pose] == b_pose)[0]))
    return actions


def to_networkx(next_pose: np.ndarray, actions: tuple[str, ...]):
    """A networkx DiGraph view of G (edge attribute ``action``), for analysis only."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(range(next_pose.shape[0]))
    for i, row in enumerate(next_pose):
        for a, j in enumerate(row):
            if j >= 0 and j != i:
                g.add_edge(i, int(j), action=actions[a])
    return g

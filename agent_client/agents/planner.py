"""Route planning on the corridor network for the heuristic agents: Dijkstra with per-plan edge weights.

:class:`RoutePlanner` holds the scenario's corridor network once per scenario (shared by every heuristic
agent through :func:`route_planner`): each edge in a canonical direction a -> b, sampled every ≤100 m for
the risk integrals, and the edge weights and routes built from per-edge arrays. It knows nothing about
hazards: the agent turns its own estimate into per-edge values (:meth:`RoutePlanner.edge_values`) and
weights (:meth:`RoutePlanner.edge_weights`), and gets back per-vertiport costs and paths.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import networkx as nx
import numpy as np

SAMPLE_M = 100.0  # path sampling step for the risk integral
_SRC = "__aamcm_heuristic_source__"

# edge weights per canonical edge id, a -> b and b -> a; None hides the edge from Dijkstra
Weights = list[float | None]


def sample_segments(a: np.ndarray, b: np.ndarray, step: float = SAMPLE_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points every ≤ ``step`` m along segments a[k] → b[k] (mid-points of equal pieces), the metres each
    stands for, and the segment index of each."""
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    n = np.maximum(1, np.ceil(length / step).astype(np.int64))
    seg = np.repeat(np.arange(len(a)), n)
    first = np.cumsum(n) - n
    j = np.arange(int(n.sum())) - np.repeat(first, n)
    u = (j + 0.5) / n[seg]
    pts = a[seg] + (b - a)[seg] * u[:, None]
    return pts, (length / n)[seg], seg


@dataclass
class Plan:
    """A reroute the agent may issue: to ``vertiport`` along ``waypoints`` (vertiport last)."""

    vertiport: int
    waypoints: np.ndarray  # (K, 2), vertiport last
    length: float
    risk: float
    flyable: bool
    network: bool


@dataclass
class VertiportRoutes:
    """Shortest routes from one network node to every vertiport (inf / None where none is usable)."""

    cost: np.ndarray  # (V,) Dijkstra cost
    length: np.ndarray  # (V,) metres
    integral: np.ndarray  # (V,) sum of the per-edge values passed to :meth:`RoutePlanner.routes_from`
    paths: list[list[str] | None]  # node ids, the start node first and the vertiport last


class RoutePlanner:
    """The corridor network prepared for Dijkstra with per-plan edge weights (shared by the heuristics)."""

    def __init__(self, scenario) -> None:
        self.scenario = scenario
        self.g = nx.Graph(scenario.graph)  # a mutable copy: the virtual source is added per plan
        self.vp_ids = scenario.vertiport_ids
        self.vp_xy = np.asarray(scenario.vertiport_xy, dtype=float)
        self.xy = {n: np.array([d["x"], d["y"]]) for n, d in self.g.nodes(data=True)}
        self.net_idx = np.asarray(scenario.network_node_indices)
        self.net_xy = np.asarray(scenario.node_xy)[self.net_idx]
        self.net_ids = [scenario.node_ids[i] for i in self.net_idx]
        self.edges: list[tuple[str, str]] = []
        for k, (a, b, d) in enumerate(self.g.edges(data=True)):
            d["eid"] = k  # every edge sampled once, in a canonical direction a -> b
            self.edges.append((a, b))
        self.n_edges = len(self.edges)
        self.edge_a = [a for a, _ in self.edges]
        self.dir_a = np.array([self.xy[a] for a, _ in self.edges])
        self.dir_b = np.array([self.xy[b] for _, b in self.edges])
        self.samp_xy, self.samp_w, self.samp_e = sample_segments(self.dir_a, self.dir_b)
        self.length = np.array([self.g.edges[e]["length"] for e in self.edges])
        self.eid = {**{(a, b): k for k, (a, b) in enumerate(self.edges)},
                    **{(b, a): k for k, (a, b) in enumerate(self.edges)}}

    # -- per-edge arrays -------------------------------------------------------------------------
    def edge_values(self, per_sample: np.ndarray) -> np.ndarray:
        """Sum of a per-sample quantity weighted by the metres each sample stands for, per edge."""
        return np.bincount(self.samp_e, weights=per_sample * self.samp_w, minlength=self.n_edges)

    def edge_weights(self, hidden: np.ndarray, extra: tuple[np.ndarray, np.ndarray] | None = None,
                     add: np.ndarray | None = None) -> tuple[Weights, Weights]:
        """Dijkstra weights per edge flown a -> b and b -> a: the length, times ``1 + extra[0|1]`` (a relative
        cost per direction) when given, plus ``add`` when given; None where ``hidden``."""
        base_f = self.length if extra is None else self.length * (1.0 + extra[0])
        base_r = self.length if extra is None else self.length * (1.0 + extra[1])
        if add is not None:
            base_f, base_r = base_f + add, base_r + add
        hid = hidden.tolist()
        fw = [None if h else w for h, w in zip(hid, base_f.tolist(), strict=True)]
        rv = [None if h else w for h, w in zip(hid, base_r.tolist(), strict=True)]
        return fw, rv

    def edge_ids(self, path: Sequence[str]) -> list[int]:
        """Canonical edge ids along a path of network node ids."""
        return [self.eid[ab] for ab in zip(path[:-1], path[1:], strict=True)]

    def route_xy(self, path: Sequence[str]) -> np.ndarray:
        """The waypoints (K, 2) of a path of node ids."""
        return np.array([self.xy[nid] for nid in path])

    # -- Dijkstra --------------------------------------------------------------------------------
    @staticmethod
    def _weight(fw: Weights, rv: Weights, edge_a: list[str]) -> Callable:
        def weight(u, _v, d):
            e = d["eid"]
            return fw[e] if edge_a[e] == u else rv[e]

        return weight

    def routes_from(self, node: str, fw: Weights, rv: Weights, integrand: np.ndarray) -> VertiportRoutes:
        """Dijkstra (networkx) from network node ``node`` over the edges not hidden: per vertiport the cost,
        length, sum of ``integrand`` (a per-edge array) along the route, and the path."""
        dist, paths = nx.single_source_dijkstra(self.g, node, weight=self._weight(fw, rv, self.edge_a))
        nv = len(self.vp_ids)
        cost, length, h = np.full(nv, np.inf), np.full(nv, np.inf), np.full(nv, np.inf)
        vp_paths: list[list[str] | None] = [None] * nv
        for k, vid in enumerate(self.vp_ids):
            path = paths.get(vid)
            if path is None:
                continue
            eids = self.edge_ids(path)
            cost[k] = dist[vid]
            length[k] = self.length[eids].sum()
            h[k] = integrand[eids].sum()
            vp_paths[k] = path
        return VertiportRoutes(cost, length, h, vp_paths)

    def dijkstra(self, entries: list[str], entry_len: np.ndarray, fwd: Weights, rev: Weights, entry_w: Weights
                 ) -> tuple[dict, dict]:
        """Shortest paths (networkx Dijkstra) from a virtual source joined to ``entries``.

        ``fwd[e]`` / ``rev[e]``: weight of edge e flown a -> b / b -> a (None = edge hidden); ``entry_w[j]``:
        weight of the straight leg to ``entries[j]`` (None = hidden). Returns (cost, path) by node id; each
        path starts with the virtual source, then the entry node."""
        g = self.g
        g.add_node(_SRC)
        n = self.n_edges
        for j, nid in enumerate(entries):
            g.add_edge(_SRC, nid, length=float(entry_len[j]), eid=n + j)
        fw = list(fwd) + list(entry_w)
        rv = list(rev) + list(entry_w)
        edge_a = self.edge_a + [_SRC] * len(entries)
        try:
            return nx.single_source_dijkstra(g, _SRC, weight=self._weight(fw, rv, edge_a))
        finally:
            g.remove_node(_SRC)


@lru_cache(maxsize=4)
def route_planner(scenario) -> RoutePlanner:
    """The scenario's planner, built once per scenario and shared by the agents."""
    return RoutePlanner(scenario)

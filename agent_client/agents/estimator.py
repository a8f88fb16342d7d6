"""What a heuristic agent knows about hazards, learnt from its own observations only (no hazard map).

Each step, every sensed P_H sample above the sensor floor is inverted to a distance
``d = σ·sqrt(−2 ln P_H)`` from a known point (σ from the config): the two route waypoints, the 20 ring
probes and ownship (folded every step into the aircraft's :class:`Memory`) and the vertiports (read at
plan time). From them:

- *centres*: the ring + ownship probes are trilaterated by linear least squares (:func:`ring_fix`,
  ``2 q·c − |c|² = |q|² − d²`` in the unknowns c, |c|²; vectorised over aircraft, weighted by which probes
  sense anything); a fit whose residuals exceed 20 m (two fields in view) is rejected. A sample with
  d < 25 m is itself a centre (a hazard on a network node gives P_H = 1 at that waypoint). Three or more
  remembered circles are trilaterated the same way (:func:`trilaterate`).
- *circles*: a sample not explained by a known centre says "a centre lies at distance d from this point";
  until it is explained, the estimate takes the worst case on that circle,
  ``P̂(x) = exp(−(|x − w| − d)² / 2σ²)``.
- the estimated field (:meth:`Memory.field`) is the max over centres (``exp(−|x − c|²/2σ²)``) and circles.
  Centres are merged when within 150 m (the newer fix wins, so a slowly moving field is followed); hazards
  far from every probe the aircraft flew past stay unknown, which is the paper's "lack of global
  information".

The agents that use it are in :mod:`agent_client.agents.heuristic` (docs/results.md describes them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

CENTRE_TOL_M = 25.0  # a sample this close to a centre is the centre
EXPLAIN_TOL_M = 40.0  # a circle is explained by a centre this close to it
MERGE_M = 150.0  # two fixes this close are the same hazard
FIT_TOL_M = 20.0  # a trilateration with larger residuals is rejected
MAX_CIRCLES = 24


def erf(x: np.ndarray) -> np.ndarray:
    """Error function (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7), vectorised, for x >= 0."""
    x = np.asarray(x, dtype=float)
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))))
    return 1.0 - poly * np.exp(-x * x)


def p_to_distance(p: np.ndarray, sigma: float) -> np.ndarray:
    """Invert P_H = exp(−d²/2σ²): the distance [m] to the centre of a sample ``p`` in (0, 1]."""
    p = np.clip(np.asarray(p, dtype=float), 1e-300, 1.0)
    return sigma * np.sqrt(-2.0 * np.log(p))


def trilaterate(points: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Least-squares centre of circles (points (k, 2), radii (k,)); None if fewer than 3 or degenerate.

    Solves 2 q·c − s = |q|² − d² for (c, s = |c|²) in coordinates relative to the points' mean; returns
    (centre, max |residual| [m])."""
    pts = np.asarray(points, dtype=float)
    d = np.asarray(dist, dtype=float)
    if len(pts) < 3:
        return None
    o = pts.mean(axis=0)
    q = pts - o
    a = np.column_stack([2.0 * q, -np.ones(len(q))])
    b = (q**2).sum(axis=1) - d**2
    m = a.T @ a
    if not np.isfinite(m).all() or np.linalg.cond(m) > 1e12:
        return None
    sol = np.linalg.solve(m, a.T @ b)
    c = sol[:2]
    res = float(np.abs(np.hypot(*(q - c).T) - d).max())
    return c + o, res


def ring_fix(ring_rel: np.ndarray, p: np.ndarray, floor: float, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised trilateration of the ring + ownship probes of many aircraft.

    ``ring_rel`` (K, 2) probe offsets from ownship [m], ``p`` (n, K) sensed P_H. Returns the centres
    relative to ownship (n, 2) and whether each fit is good (≥3 probes sensing, residuals ≤ 20 m)."""
    n = len(p)
    w = (p > floor).astype(float)
    d2 = np.where(w > 0, -2.0 * sigma**2 * np.log(np.clip(p, 1e-300, 1.0)), 0.0)
    a = np.column_stack([2.0 * ring_rel, -np.ones(len(ring_rel))])  # (K, 3)
    b = (ring_rel**2).sum(axis=1)[None, :] - d2  # (n, K)
    m = np.einsum("nk,ka,kb->nab", w, a, a)
    v = np.einsum("nk,ka,nk->na", w, a, b)
    ok = w.sum(axis=1) >= 3
    det = np.linalg.det(m)
    ok &= np.abs(det) > 1e-3
    c = np.zeros((n, 2))
    if ok.any():
        sol = np.linalg.solve(m[ok] + np.eye(3) * 1e-12, v[ok][:, :, None])[:, :, 0]
        c[ok] = sol[:, :2]
        dist = np.hypot(ring_rel[None, :, 0] - c[ok, None, 0], ring_rel[None, :, 1] - c[ok, None, 1])
        res = np.where(w[ok] > 0, np.abs(dist - np.sqrt(d2[ok])), 0.0).max(axis=1)
        good = res <= FIT_TOL_M
        idx = np.flatnonzero(ok)
        ok[idx[~good]] = False
    return c, ok


@dataclass
class Memory:
    """What the agent remembers of one aircraft's flight."""

    flight: str = ""
    centres: list[np.ndarray] = field(default_factory=list)
    circles: list[tuple[float, float, float]] = field(default_factory=list)
    version: int = 0  # bumped when a hazard not known before is learnt
    planned: bool = False
    plan_k: int = -(10**9)
    plan_version: int = -1
    plan_flyable: bool = False
    plan_target: int = -1
    plan_wpts: np.ndarray | None = None
    _arr_key: int = -1
    _refined: int = 0
    _c: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _k: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    _kk: tuple = ()
    _kk_key: int = -1

    # -- knowledge -------------------------------------------------------------------------------
    def explained(self, x: float, y: float, d: float) -> bool:
        return any(abs(math.hypot(c[0] - x, c[1] - y) - d) < EXPLAIN_TOL_M for c in self.centres)

    def add_centre(self, c: np.ndarray) -> bool:
        """Add a centre fix; True if it is a hazard not known before (a fix of a known one refines it)."""
        c = np.asarray(c, dtype=float)
        for i, old in enumerate(self.centres):
            gap = math.hypot(old[0] - c[0], old[1] - c[1])
            if gap < MERGE_M:
                if gap > 1.0:
                    self.centres[i] = c
                    self._refined += 1
                return False
        self.centres.append(c)
        self.circles = [k for k in self.circles if not self.explained(*k)]
        self.version += 1
        return True

    def add_circle(self, x: float, y: float, d: float) -> bool:
        if self.explained(x, y, d):
            return False
        for cx, cy, cd in self.circles:
            if math.hypot(cx - x, cy - y) < 50.0 and abs(cd - d) < 30.0:
                return False
        self.circles.append((float(x), float(y), float(d)))
        if len(self.circles) > MAX_CIRCLES:
            self.circles.pop(0)
        self.version += 1
        if len(self.circles) >= 3:
            arr = np.array(self.circles)
            if np.ptp(arr[:, 0]) + np.ptp(arr[:, 1]) > 200.0:
                fit = trilaterate(arr[:, :2], arr[:, 2])
                if fit is not None and fit[1] <= 2 * FIT_TOL_M:
                    self.add_centre(fit[0])
        return True

    def add_sample(self, x: float, y: float, d: float) -> bool:
        if d < CENTRE_TOL_M:
            return self.add_centre(np.array([x, y]))
        return self.add_circle(x, y, d)

    @property
    def knows_something(self) -> bool:
        return bool(self.centres or self.circles)

    @property
    def key(self) -> int:
        """Changes whenever the estimate changes (new hazards or refined centres)."""
        return self.version * 100003 + self._refined

    def field(self, px: np.ndarray, py: np.ndarray, sigma: float) -> np.ndarray:
        """The estimated P_H at points ``px``, ``py`` (1-D arrays)."""
        if self._arr_key != self.key:
            self._c = np.array(self.centres, dtype=float).reshape(-1, 2)
            self._k = np.array(self.circles, dtype=float).reshape(-1, 3)
            self._arr_key = self.key
        best = np.full(np.shape(px), np.inf)
        if len(self._c):
            d2 = (px[:, None] - self._c[None, :, 0]) ** 2 + (py[:, None] - self._c[None, :, 1]) ** 2
            best = np.minimum(best, d2.min(axis=1))
        if len(self._k):
            r = np.hypot(px[:, None] - self._k[None, :, 0], py[:, None] - self._k[None, :, 1]) - self._k[None, :, 2]
            best = np.minimum(best, (r * r).min(axis=1))
        return np.exp(best * (-0.5 / sigma**2))

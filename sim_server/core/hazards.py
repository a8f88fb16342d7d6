"""Hazard regions and their field P_H(x, y) = exp(−d²/2σ²) (docs/model.md#9-hazards), per episode, vectorised.

The core owns the arrays; the loss_of_control and nofly plugins place, move and check them.
"""

from __future__ import annotations

import numpy as np

LOSS_OF_CONTROL = 0
NOFLY = 1
KIND_NAMES = ("loss_of_control", "nofly")
FIELD_CUTOFF_SIGMA = 10.0  # beyond 10 sigma P_H < 2e-22: probes that far from every hazard read 0


class HazardSet:
    """Up to ``capacity`` hazards per episode: centre [m], spread σ [m], kind, on/off, velocity [m/s]."""

    def __init__(self, n_episodes: int, capacity: int) -> None:
        self.capacity = capacity
        self.xy = np.zeros((n_episodes, capacity, 2))
        self.sigma = np.ones((n_episodes, capacity))
        self.kind = np.zeros((n_episodes, capacity), dtype=np.int8)
        self.on = np.zeros((n_episodes, capacity), dtype=bool)
        self.velocity = np.zeros((n_episodes, capacity, 2))
        self.version = 0  # bumped on every change, so cached fields know when to recompute

    def add(self, ep: int, kind: int, x: float, y: float, sigma: float, vx: float = 0.0, vy: float = 0.0) -> int:
        free = np.flatnonzero(~self.on[ep])
        if len(free) == 0:
            raise ValueError(f"no room for another hazard (capacity {self.capacity})")
        h = int(free[0])
        self.xy[ep, h] = (x, y)
        self.sigma[ep, h] = sigma
        self.kind[ep, h] = kind
        self.on[ep, h] = True
        self.velocity[ep, h] = (vx, vy)
        self.version += 1
        return h

    def remove(self, ep: int, h: int) -> None:
        self.on[ep, h] = False
        self.version += 1

    def clear(self) -> None:
        self.on[:] = False
        self.velocity[:] = 0.0
        self.version += 1

    def move(self, dt: float) -> None:
        """Advance moving hazards by ``dt`` seconds."""
        if self.on.any() and np.any(self.velocity):
            self.xy += self.velocity * dt
            self.version += 1

    def field(self, ep: np.ndarray, px: np.ndarray, py: np.ndarray, kind: int | None = None) -> np.ndarray:
        """max over the episode's hazards of P_H at points (px, py); ``ep`` (S,), points (S, K) or (S,)."""
        live = self.on if kind is None else self.on & (self.kind == kind)
        cols = np.flatnonzero(live.any(axis=0))  # only the hazard columns in use somewhere
        if len(cols) == 0:
            return np.zeros(np.shape(px))
        squeeze = np.ndim(px) == 1
        px2 = px[:, None] if squeeze else px
        py2 = py[:, None] if squeeze else py
        if self.on.shape[0] == 1:  # one episode: broadcast instead of gathering per slot
            on = live[0, cols][None, None, :]
            cx, cy = self.xy[0, cols, 0], self.xy[0, cols, 1]
            inv = (-0.5 / self.sigma[0, cols] ** 2)[None, None, :]
            d2 = (px2[:, :, None] - cx) ** 2 + (py2[:, :, None] - cy) ** 2
        else:
            on = live[ep][:, cols][:, None, :]
            c = self.xy[ep][:, cols]  # (S, H', 2)
            inv = (-0.5 / self.sigma[ep][:, cols] ** 2)[:, None, :]
            d2 = (px2[:, :, None] - c[:, None, :, 0]) ** 2 + (py2[:, :, None] - c[:, None, :, 1]) ** 2
        e = np.exp(d2 * inv) * on
        val = e[:, :, 0]
        for h in range(1, len(cols)):  # faster than .max(axis=2) over a short last axis
            val = np.maximum(val, e[:, :, h])
        return val[:, 0] if squeeze else val

    def near_any(self, ep: np.ndarray, x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
        """Indices of points (S,) within ``radius`` + FIELD_CUTOFF_SIGMA·σ of some hazard of their episode."""
        cols = np.flatnonzero(self.on.any(axis=0))
        if len(cols) == 0:
            return np.zeros(0, dtype=np.int64)
        if self.on.shape[0] == 1:
            on = self.on[0, cols][None, :]
            c = self.xy[0, cols][None, :, :]
            lim = (radius + FIELD_CUTOFF_SIGMA * self.sigma[0, cols])[None, :]
        else:
            on = self.on[ep][:, cols]
            c = self.xy[ep][:, cols]
            lim = radius + FIELD_CUTOFF_SIGMA * self.sigma[ep][:, cols]
        ex = x[:, None] - c[:, :, 0]
        ey = y[:, None] - c[:, :, 1]
        return np.flatnonzero((on & (ex * ex + ey * ey < lim * lim)).any(axis=1))

    def nearest(self, ep: np.ndarray, x: np.ndarray, y: np.ndarray, kind: int) -> tuple[np.ndarray, np.ndarray]:
        """Distance [m] to the nearest hazard of ``kind`` and its P_H, for points (S,)."""
        live = self.on & (self.kind == kind)
        cols = np.flatnonzero(live.any(axis=0))
        if len(cols) == 0:
            return np.full(len(x), np.inf), np.zeros(len(x))
        if self.on.shape[0] == 1:
            on = live[0, cols][None, :]
            c = self.xy[0, cols][None, :, :]
        else:
            on = live[ep][:, cols]
            c = self.xy[ep][:, cols]
        ex = x[:, None] - c[:, :, 0]
        ey = y[:, None] - c[:, :, 1]
        d = np.where(on, np.sqrt(ex * ex + ey * ey), np.inf)
        h = d.argmin(axis=1)
        dmin = d[np.arange(len(x)), h]
        sig = self.sigma[ep, cols[h]]
        return dmin, np.where(np.isfinite(dmin), np.exp(-(dmin**2) / (2 * sig**2)), 0.0)


def straight_path_hazard(hazards: HazardSet, ep: np.ndarray, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray,
                         y1: np.ndarray, samples: int = 32) -> np.ndarray:
    """Accumulated P_H (sum over ``samples`` evenly spaced points) along straight segments, (S,)."""
    u = np.linspace(0.0, 1.0, samples)
    px = x0[:, None] + (x1 - x0)[:, None] * u
    py = y0[:, None] + (y1 - y0)[:, None] * u
    return hazards.field(ep, px, py).sum(axis=1)

"""The core's view of the observation: slices, offsets and normalisation of the feature table.

What each feature means: docs/model.md#12-observation. The features themselves (names, units, scales, order)
are declared once, in :mod:`protocol.features`, because the wire carries them; this module re-exports them and
adds what the core and the agents compute from the table: the :class:`ObservationLayout` of a scenario of any
vertiport count (index by name, scales, the slices of the three blocks and of the repeated groups) and the
normalisation. The module-level constants (:data:`FEATURES`, :data:`INDEX`, :data:`OBS_DIM` = 128, the slices,
...) are the layout of the default scenario nyc (29 vertiports).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from protocol.features import (
    FEATURES,
    FIXED_DIM,
    N_THETA,
    N_VERTIPORTS,
    N_WPT,
    NAMES,
    OBS_DIM,
    VP_FEATURES,
    Feature,
    feature_table,
    is_obs_dim,
)


@dataclass(frozen=True, eq=False)
class ObservationLayout:
    """The observation table of a scenario with ``n_vertiports`` vertiports: 41 + 3·n features."""

    n_vertiports: int
    features: tuple[Feature, ...] = field(repr=False)
    names: tuple[str, ...] = field(init=False, repr=False)
    index: dict[str, int] = field(init=False, repr=False)
    dim: int = field(init=False)
    scales: np.ndarray = field(init=False, repr=False)  # (dim,) float32
    own_slice: slice = field(init=False)  # O_t, 17
    wpt_slice: slice = field(init=False)  # the N_WPT waypoint groups (4 each) inside O_t
    dest_slice: slice = field(init=False)  # V_t, 24
    vp_slice: slice = field(init=False)  # h_t, 3 per vertiport
    vp_dist: np.ndarray = field(init=False, repr=False)  # (n,) column of each vertiport's distance
    vp_bearing: np.ndarray = field(init=False, repr=False)  # (n,) its relative bearing
    vp_p_hazard: np.ndarray = field(init=False, repr=False)  # (n,) P_H there

    def __post_init__(self) -> None:
        put = object.__setattr__
        names = tuple(x.name for x in self.features)
        put(self, "names", names)
        put(self, "index", {nm: i for i, nm in enumerate(names)})
        put(self, "dim", len(names))
        scales = np.array([x.scale for x in self.features], dtype=np.float32)
        scales.setflags(write=False)
        put(self, "scales", scales)
        own = slice(0, 9 + 4 * N_WPT)
        dest = slice(own.stop, own.stop + 3 + N_THETA + 1)
        vp = slice(dest.stop, dest.stop + VP_FEATURES * self.n_vertiports)
        put(self, "own_slice", own)
        put(self, "wpt_slice", slice(9, 9 + 4 * N_WPT))
        put(self, "dest_slice", dest)
        put(self, "vp_slice", vp)
        for k, name in enumerate(("vp_dist", "vp_bearing", "vp_p_hazard")):
            cols = np.arange(vp.start + k, vp.stop, VP_FEATURES)
            cols.setflags(write=False)
            put(self, name, cols)

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        """The learning variant of observations of this layout (any leading shape)."""
        return np.clip(obs / self.scales, -10.0, 10.0).astype(np.float32)


def observation_layout(n_vertiports: int = N_VERTIPORTS) -> ObservationLayout:
    """The observation table for a scenario of ``n_vertiports`` vertiports (29: nyc's, the module constants);
    one object per count."""
    n = int(n_vertiports)
    if n < 1:
        raise ValueError(f"a scenario needs at least 1 vertiport for an observation layout, got {n}")
    return _layout(n)


@lru_cache(maxsize=64)
def _layout(n: int) -> ObservationLayout:
    return ObservationLayout(n, feature_table(n))


def layout_for_dim(dim: int) -> ObservationLayout:
    """The layout whose vector has ``dim`` features (41 + 3·V); ValueError if no scenario gives that width."""
    n, rest = divmod(int(dim) - FIXED_DIM, VP_FEATURES)
    if n < 1 or rest:
        raise ValueError(f"an observation of {dim} features is not {FIXED_DIM} + {VP_FEATURES} per vertiport")
    return observation_layout(n)


NYC_LAYOUT = observation_layout(N_VERTIPORTS)  # its features, names and dim are FEATURES, NAMES, OBS_DIM
INDEX: dict[str, int] = NYC_LAYOUT.index
SCALES = NYC_LAYOUT.scales

# Slices of the three blocks and of the repeated groups, for code that reads tokens (attention agents).
OWN_SLICE = NYC_LAYOUT.own_slice  # O_t, 17
WPT_SLICE = NYC_LAYOUT.wpt_slice  # the N_WPT waypoint tokens (4 each) inside O_t
DEST_SLICE = NYC_LAYOUT.dest_slice  # V_t, 24
VP_SLICE = NYC_LAYOUT.vp_slice  # h_t, 87 on nyc (a scenario of V vertiports: 3·V from VP_SLICE.start on)


def normalise(obs: np.ndarray) -> np.ndarray:
    """The learning variant of an observation (any leading shape): raw / scale, clipped to [-10, 10]; the
    layout follows the vector's width (128 on nyc, 41 + 3·V for V vertiports)."""
    obs = np.asarray(obs)
    scales = SCALES if obs.shape[-1] == OBS_DIM else layout_for_dim(obs.shape[-1]).scales
    return np.clip(obs / scales, -10.0, 10.0).astype(np.float32)


__all__ = [
    "DEST_SLICE", "FEATURES", "FIXED_DIM", "INDEX", "N_THETA", "N_VERTIPORTS", "N_WPT", "NAMES", "NYC_LAYOUT",
    "OBS_DIM", "OWN_SLICE", "SCALES", "VP_FEATURES", "VP_SLICE", "WPT_SLICE", "Feature", "ObservationLayout",
    "is_obs_dim", "layout_for_dim", "normalise", "observation_layout",
]

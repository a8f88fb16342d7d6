"""The ownship observation s_t = O_t || V_t || h_t: names, units, order and normalisation.

What each feature means: docs/model.md#12-observation.

This table is the one place the features are declared; the core builds the vector in this order, the
wire protocol documents it from here, the Gym adapter derives its spaces from it and the agents index it
by name. O_t (17) and V_t (24) are fixed; h_t has 3 features per vertiport of the scenario, so a scenario
of V vertiports has 41 + 3·V features: :func:`observation_layout` gives the table for any V, and the
module-level constants (:data:`FEATURES`, :data:`INDEX`, :data:`OBS_DIM` = 128, the slices, ...) are the
layout of the default scenario nyc (29 vertiports). The vertiport block is the last one, so the first 41
features have the same names and positions in every layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

N_WPT = 2  # route waypoints in O_t
N_THETA = 20  # hazard probes on the ring of radius R_field around ownship
N_VERTIPORTS = 29  # of the default scenario nyc; other scenarios: observation_layout(n)
VP_FEATURES = 3  # per vertiport in h_t: distance, bearing, P_H


@dataclass(frozen=True)
class Feature:
    """One observation feature: its name, unit and the scale that maps it to about [-1, 1]."""

    name: str
    unit: str
    scale: float  # normalised value = raw / scale (clipped to [-10, 10])
    description: str


def _features(n_vertiports: int) -> list[Feature]:
    f: list[Feature] = [
        Feature("heading", "deg", 180.0, "true heading psi, [0, 360)"),
        Feature("altitude", "m", 1000.0, "altitude z above ground"),
        Feature("accel_h", "m/s^2", 2.0, "horizontal acceleration dv_xy/dt"),
        Feature("tas_h", "m/s", 50.0, "horizontal true airspeed v_xy"),
        Feature("energy", "kWh", 100.0, "remaining battery energy E"),
        Feature("energy_rate", "kWh/s", 0.15, "energy used per second E_dot (>= 0)"),
        Feature("p_casualty", "1", 1.0, "P_c if the aircraft fell now"),
        Feature("wind_north", "m/s", 5.0, "wind component towards north W_y"),
        Feature("wind_east", "m/s", 5.0, "wind component towards east W_x"),
    ]
    for j in range(1, N_WPT + 1):
        f += [
            Feature(f"wpt{j}_dx", "m", 10000.0, f"route waypoint {j}: east offset from ownship"),
            Feature(f"wpt{j}_dy", "m", 10000.0, f"route waypoint {j}: north offset from ownship"),
            Feature(f"wpt{j}_p_hazard", "1", 1.0, f"route waypoint {j}: hazard field P_H"),
            Feature(f"wpt{j}_dist_dest", "m", 10000.0, f"route waypoint {j}: route distance to destination"),
        ]
    f += [
        Feature("dest_bearing", "deg", 180.0, "bearing to destination relative to heading, [-180, 180)"),
        Feature("dest_dist", "m", 10000.0, "straight distance to destination rho_dest"),
        Feature("dest_p_hazard", "1", 1.0, "P_H at the destination"),
    ]
    for j in range(N_THETA):
        f.append(Feature(f"ring{j:02d}_p_hazard", "1", 1.0, f"P_H at bearing {j * 360 // N_THETA} deg, R_field away"))
    f.append(Feature("own_p_hazard", "1", 1.0, "P_H at ownship"))
    for i in range(n_vertiports):
        f += [
            Feature(f"vp{i:02d}_dist", "m", 10000.0, f"vertiport {i}: distance from ownship"),
            Feature(f"vp{i:02d}_bearing", "deg", 180.0, f"vertiport {i}: bearing relative to heading"),
            Feature(f"vp{i:02d}_p_hazard", "1", 1.0, f"vertiport {i}: P_H at the vertiport"),
        ]
    return f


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


FIXED_DIM = 9 + 4 * N_WPT + 3 + N_THETA + 1  # O_t and V_t: 41, the same in every layout


def observation_layout(n_vertiports: int = N_VERTIPORTS) -> ObservationLayout:
    """The observation table for a scenario of ``n_vertiports`` vertiports (29: nyc's, the module constants);
    one object per count."""
    n = int(n_vertiports)
    if n < 1:
        raise ValueError(f"a scenario needs at least 1 vertiport for an observation layout, got {n}")
    return _layout(n)


@lru_cache(maxsize=64)
def _layout(n: int) -> ObservationLayout:
    return ObservationLayout(n, tuple(_features(n)))


def layout_for_dim(dim: int) -> ObservationLayout:
    """The layout whose vector has ``dim`` features (41 + 3·V); ValueError if no scenario gives that width."""
    n, rest = divmod(int(dim) - FIXED_DIM, VP_FEATURES)
    if n < 1 or rest:
        raise ValueError(f"an observation of {dim} features is not {FIXED_DIM} + {VP_FEATURES} per vertiport")
    return observation_layout(n)


def is_obs_dim(dim: int) -> bool:
    """Whether ``dim`` is the observation width of some scenario (41 + 3·V, V ≥ 1)."""
    n, rest = divmod(int(dim) - FIXED_DIM, VP_FEATURES)
    return n >= 1 and rest == 0


NYC_LAYOUT = observation_layout(N_VERTIPORTS)
FEATURES: tuple[Feature, ...] = NYC_LAYOUT.features
NAMES: tuple[str, ...] = NYC_LAYOUT.names
INDEX: dict[str, int] = NYC_LAYOUT.index
OBS_DIM = NYC_LAYOUT.dim
SCALES = NYC_LAYOUT.scales

# Slices of the three blocks and of the repeated groups, for code that reads tokens (attention agents).
OWN_SLICE = NYC_LAYOUT.own_slice  # O_t, 17
WPT_SLICE = NYC_LAYOUT.wpt_slice  # the N_WPT waypoint tokens (4 each) inside O_t
DEST_SLICE = NYC_LAYOUT.dest_slice  # V_t, 24
VP_SLICE = NYC_LAYOUT.vp_slice  # h_t, 87 on nyc (a scenario of V vertiports: 3·V from VP_SLICE.start on)

if OBS_DIM != 128:  # the paper's 128 features on nyc (also checked under -O)
    raise ImportError(f"sim_server.core.features: the nyc layout has {OBS_DIM} features, not 128")


def normalise(obs: np.ndarray) -> np.ndarray:
    """The learning variant of an observation (any leading shape): raw / scale, clipped to [-10, 10]; the
    layout follows the vector's width (128 on nyc, 41 + 3·V for V vertiports)."""
    obs = np.asarray(obs)
    scales = SCALES if obs.shape[-1] == OBS_DIM else layout_for_dim(obs.shape[-1]).scales
    return np.clip(obs / scales, -10.0, 10.0).astype(np.float32)

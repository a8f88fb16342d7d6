"""The observation's feature table s_t = O_t || V_t || h_t: names, units, order and normalisation scales.

What each feature means: docs/model.md#12-observation.

This table is the one place the features are declared. It is wire vocabulary (the wire carries the vector in
this order and documents it from here), so it lives in the bottom layer; the core builds the vector in this
order and derives its slices and offsets from it (:mod:`sim_server.core.features`), the Gym adapter derives
its spaces from it and the agents index it by name. O_t (17) and V_t (24) are fixed; h_t has 3 features per
vertiport of the scenario, so a scenario of V vertiports has 41 + 3·V features: :func:`feature_table` gives
the table for any V, and :data:`FEATURES`, :data:`NAMES` and :data:`OBS_DIM` = 128 are those of the default
scenario nyc (29 vertiports). The vertiport block is the last one, so the first 41 features have the same names
and positions in every table.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

N_WPT = 2  # route waypoints in O_t
N_THETA = 20  # hazard probes on the ring of radius R_field around ownship
N_VERTIPORTS = 29  # of the default scenario nyc; other scenarios: feature_table(n)
VP_FEATURES = 3  # per vertiport in h_t: distance, bearing, P_H


@dataclass(frozen=True)
class Feature:
    """One observation feature: its name, unit and the scale that maps it to about [-1, 1]."""

    name: str
    unit: str
    scale: float  # normalised value = raw / scale (clipped to [-10, 10])
    description: str


@lru_cache(maxsize=64)
def feature_table(n_vertiports: int = N_VERTIPORTS) -> tuple[Feature, ...]:
    """The features of a scenario with ``n_vertiports`` vertiports, in vector order (41 + 3·n)."""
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
    return tuple(f)


FIXED_DIM = 9 + 4 * N_WPT + 3 + N_THETA + 1  # O_t and V_t: 41, the same in every table


def is_obs_dim(dim: int) -> bool:
    """Whether ``dim`` is the observation width of some scenario (41 + 3·V, V ≥ 1)."""
    n, rest = divmod(int(dim) - FIXED_DIM, VP_FEATURES)
    return n >= 1 and rest == 0


FEATURES: tuple[Feature, ...] = feature_table(N_VERTIPORTS)
NAMES: tuple[str, ...] = tuple(x.name for x in FEATURES)
OBS_DIM = len(FEATURES)
if OBS_DIM != 128:  # the width every shipped policy and the wire's default shape assume (checked under -O too)
    raise ImportError(f"protocol.features: the nyc table has {OBS_DIM} features, not 128")

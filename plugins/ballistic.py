"""Ballistic descent of a disabled aircraft, the casualty probability at its impact point, and the
population penalty of the reward.

Fall model: a point mass m with constant drag area CdA falling in still air of density rho,

    m dv/dt = -1/2 rho CdA |v| v + m g (down),

from altitude h [m above ground] with horizontal air-relative speed v0 and no vertical speed (a cruising
aircraft whose energy ran out or that lost control). No lift, no autorotation or glide, no tumbling
(CdA fixed), ground flat at altitude 0. :class:`BallisticTable` integrates it once, with fixed-step
RK4, for all initial speeds of a grid v0 in [0, 120] m/s together (numpy arrays over v0) down to
h_max = 2500 m, and reads every altitude of a grid in h off those trajectories, solving the crossing
inside the step with the step's own acceleration (exact without drag). The h grid is uniform in
sqrt(h), where both the travel and the fall time are smooth (they go as sqrt(h) near the ground).
Bilinear interpolation on (sqrt(h), v0) gives the travel and fall time of any aircraft; above h_max
the body is taken at its h_max velocity (near terminal); above v_max the table is extrapolated
linearly in v0.

Wind: the aircraft's air-relative velocity (vx, vy) [m/s] sets the direction and speed of the fall in
the air mass, and the air mass carries it by wind*t_fall. For a wind uniform in space and constant with
height (the simulator's wind) this is exact for the point-mass model; wind shear, gusts and vertical
wind are ignored.

Defaults (:class:`BallisticConfig`): mass 2,200 kg (a 4-5 seat lift+cruise eVTOL at maximum take-off
mass, e.g. Joby S4 ~2,180 kg, Archer Midnight ~2,900 kg); CdA 4.0 m² (a fuselage-first descent; a
low value, so it over- rather than under-estimates the travel; terminal speed sqrt(2mg/(rho CdA)) =
94 m/s); ISA sea-level density 1.225 kg/m³; standard gravity 9.80665 m/s².

Casualty area: the RCC 321 basic casualty area of an inert fragment, A_c = (sqrt(A_person) +
sqrt(A_debris))², with the standing person's projected area A_person = 0.36 m² (0.6 m x 0.6 m, as in
RCC 321) and the vehicle's plan area A_debris = 49 m² (a 7 m x 7 m footprint, fuselage and wings of an
eVTOL of this class): A_c = (0.6 + 7.0)² = 57.76 m². No sheltering and no bounce/slide are modelled.

Casualty probability (people assumed uniform in the 100 m bin of area A_bin):
P_p = min(A_c / A_bin, 1) is the chance that one given person of the bin is inside the casualty area;
P_c = 1 - (1 - P_p)^N is the chance of at least one casualty among the bin's N people.

Population penalty (δT_population of the reward, docs/ground_risk.md#penalty-δt_population):
-log(1 + x/b) / log(1 + 1/b),
x = P_c * P_p, b = 0.001, in [-1, 0]: 0 when nobody is at risk, -1 at x = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PERSON_AREA_M2 = 0.36  # [m²] projected area of a standing person (RCC 321)
VEHICLE_AREA_M2 = 49.0  # [m²] plan area of the vehicle (7 m x 7 m)


def rcc321_casualty_area(vehicle_area_m2: float, person_area_m2: float = PERSON_AREA_M2) -> float:
    """RCC 321 basic casualty area (sqrt(A_person) + sqrt(A_debris))² [m²]."""
    return (math.sqrt(person_area_m2) + math.sqrt(vehicle_area_m2)) ** 2


@dataclass(frozen=True)
class BallisticConfig:
    """Constants of the fall and the casualty model; see the module doc for the sources."""

    mass_kg: float = 2200.0
    drag_area_m2: float = 4.0  # Cd*A
    air_density: float = 1.225  # [kg/m³]
    g: float = 9.80665  # [m/s²]
    vehicle_area_m2: float = VEHICLE_AREA_M2
    person_area_m2: float = PERSON_AREA_M2
    casualty_area_m2: float | None = None  # None: rcc321_casualty_area(vehicle_area_m2, person_area_m2)
    dt: float = 0.05  # [s] RK4 step of the table build
    h_max_m: float = 2500.0  # table altitude range [0, h_max]
    n_h: int = 101  # table altitudes, uniform in sqrt(h)
    v_max_mps: float = 120.0  # table speed range [0, v_max]
    n_v: int = 61  # table speeds, uniform

    def __post_init__(self) -> None:
        checks = {
            "mass_kg": self.mass_kg > 0,
            "drag_area_m2": self.drag_area_m2 >= 0,
            "air_density": self.air_density >= 0,
            "g": self.g > 0,
            "vehicle_area_m2": self.vehicle_area_m2 >= 0,
            "person_area_m2": self.person_area_m2 >= 0,
            "dt": self.dt > 0,
            "h_max_m": self.h_max_m > 0,
            "n_h": self.n_h >= 2,
            "v_max_mps": self.v_max_mps > 0,
            "n_v": self.n_v >= 2,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"BallisticConfig.{name} out of range: {getattr(self, name)}")
        if self.casualty_area_m2 is None:
            object.__setattr__(
                self, "casualty_area_m2", rcc321_casualty_area(self.vehicle_area_m2, self.person_area_m2)
            )
        elif not self.casualty_area_m2 >= 0:
            raise ValueError(f"BallisticConfig.casualty_area_m2 out of range: {self.casualty_area_m2}")

    @property
    def drag_k(self) -> float:
        """k = rho*CdA/(2m) [1/m]: the drag deceleration is k |v| v."""
        return 0.5 * self.air_density * self.drag_area_m2 / self.mass_kg

    @property
    def terminal_speed(self) -> float:
        """Vertical terminal speed sqrt(g/k) [m/s] (inf without drag)."""
        k = self.drag_k
        return math.inf if k == 0 else math.sqrt(self.g / k)


def _accel(vx, vz, k: float, g: float):
    """Acceleration (horizontal, downward) for velocity (vx, vz down) [m/s]; floats or arrays."""
    kv = k * (vx * vx + vz * vz) ** 0.5
    return -kv * vx, g - kv * vz


def _rk4(x, d, vx, vz, k: float, g: float, dt: float):
    """One RK4 step of (x, drop d, vx, vz); floats or arrays."""
    a1x, a1z = _accel(vx, vz, k, g)
    b2x, b2z = vx + 0.5 * dt * a1x, vz + 0.5 * dt * a1z
    a2x, a2z = _accel(b2x, b2z, k, g)
    b3x, b3z = vx + 0.5 * dt * a2x, vz + 0.5 * dt * a2z
    a3x, a3z = _accel(b3x, b3z, k, g)
    b4x, b4z = vx + dt * a3x, vz + dt * a3z
    a4x, a4z = _accel(b4x, b4z, k, g)
    x = x + dt / 6.0 * (vx + 2.0 * b2x + 2.0 * b3x + b4x)
    d = d + dt / 6.0 * (vz + 2.0 * b2z + 2.0 * b3z + b4z)
    vx = vx + dt / 6.0 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
    vz = vz + dt / 6.0 * (a1z + 2.0 * a2z + 2.0 * a3z + a4z)
    return x, d, vx, vz


def _crossing_tau(r, vz, az):
    """Time tau >= 0 to drop a further r >= 0 with speed vz and acceleration az (down): the small root of
    r = vz tau + az tau²/2, in the cancellation-free form 2r / (vz + sqrt(vz² + 2 az r))."""
    disc = np.maximum(vz * vz + 2.0 * az * r, 0.0)
    den = vz + np.sqrt(disc)
    return np.where(den > 0, 2.0 * r / np.where(den > 0, den, 1.0), 0.0)


def direct_fall(alt_m: float, v0: float, config: BallisticConfig, dt: float = 1e-3) -> tuple[float, float]:
    """Reference: horizontal travel [m] and fall time [s] from altitude ``alt_m`` at horizontal speed
    ``v0`` (scalars), by RK4 with step ``dt`` and the same in-step crossing rule as the table."""
    h = float(alt_m)
    if h <= 0:
        return 0.0, 0.0
    k, g = config.drag_k, config.g
    x, d, vx, vz, t = 0.0, 0.0, float(v0), 0.0, 0.0
    while True:
        x1, d1, vx1, vz1 = _rk4(x, d, vx, vz, k, g, dt)
        if d1 >= h:
            ax, az = _accel(vx, vz, k, g)
            tau = float(_crossing_tau(h - d, vz, az))
            return x + vx * tau + 0.5 * ax * tau * tau, t + tau
        x, d, vx, vz, t = x1, d1, vx1, vz1, t + dt
        if t > 1e5:
            raise RuntimeError("direct_fall did not reach the ground")


class BallisticTable:
    """Travel distance and fall time on an (altitude, speed) grid, built once from a config."""

    def __init__(self, config: BallisticConfig | None = None) -> None:
        cfg = config or BallisticConfig()
        self.config = cfg
        k, g, dt = cfg.drag_k, cfg.g, cfg.dt
        self.s_step = math.sqrt(cfg.h_max_m) / (cfg.n_h - 1)
        self.h_grid = (np.arange(cfg.n_h) * self.s_step) ** 2  # (n_h,) [m]
        self.h_grid[-1] = cfg.h_max_m
        self.v_step = cfg.v_max_mps / (cfg.n_v - 1)
        self.v_grid = np.arange(cfg.n_v) * self.v_step  # (n_v,) [m/s]

        # integrate all speeds together until every trajectory has dropped past h_max
        n_v = cfg.n_v
        x = np.zeros(n_v)
        d = np.zeros(n_v)
        vx = self.v_grid.copy()
        vz = np.zeros(n_v)
        hist = [(x, d, vx, vz)]
        max_steps = int(1e5 / dt)
        while d.min() < cfg.h_max_m:
            x, d, vx, vz = _rk4(x, d, vx, vz, k, g, dt)
            hist.append((x, d, vx, vz))
            if len(hist) > max_steps:
                raise RuntimeError("BallisticTable: the fall did not reach h_max")
        X, D, VX, VZ = (np.stack(c) for c in zip(*hist, strict=True))  # (n_steps+1, n_v)
        n_steps = X.shape[0] - 1

        # step index n with D[n] <= h < D[n+1] for every (h, v); D is increasing in time
        idx = np.empty((cfg.n_h, n_v), dtype=np.intp)
        for j in range(n_v):
            idx[:, j] = np.searchsorted(D[:, j], self.h_grid, side="right") - 1
        idx = np.clip(idx, 0, n_steps - 1)
        cols = np.broadcast_to(np.arange(n_v), idx.shape)
        xn, dn, vxn, vzn = X[idx, cols], D[idx, cols], VX[idx, cols], VZ[idx, cols]
        axn, azn = _accel(vxn, vzn, k, g)
        tau = _crossing_tau(np.maximum(self.h_grid[:, None] - dn, 0.0), vzn, azn)
        self.distance = xn + vxn * tau + 0.5 * axn * tau * tau  # (n_h, n_v) [m]
        self.t_fall = idx * dt + tau  # (n_h, n_v) [s]
        self.distance[0] = 0.0
        self.t_fall[0] = 0.0
        # velocity on reaching h_max, to continue the fall above the table at constant velocity
        top = idx[-1]
        vx_top = VX[top, np.arange(n_v)] + axn[-1] * tau[-1]
        vz_top = VZ[top, np.arange(n_v)] + azn[-1] * tau[-1]
        self._dxdh_top = vx_top / vz_top  # [m of travel per m of altitude]
        self._dtdh_top = 1.0 / vz_top  # [s per m]

    def lookup(self, alt_m: np.ndarray | float, speed: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal travel [m] and fall time [s] in still air from altitude ``alt_m`` [m] at horizontal
        speed ``speed`` [m/s] (broadcast together); altitude <= 0 gives (0, 0)."""
        cfg = self.config
        h, v = np.broadcast_arrays(np.asarray(alt_m, dtype=float), np.asarray(speed, dtype=float))
        # NaN -> 0 (np.where is several times cheaper than np.nan_to_num on small arrays)
        h = np.where(np.isnan(h), 0.0, h)
        v = np.abs(v)
        v = np.where(np.isnan(v), 0.0, v)
        hc = np.clip(h, 0.0, cfg.h_max_m)
        fs = np.sqrt(hc) / self.s_step
        i = np.minimum(fs.astype(np.intp), cfg.n_h - 2)
        a = fs - i
        fv = v / self.v_step
        j = np.minimum(fv.astype(np.intp), cfg.n_v - 2)
        b = fv - j  # > 1 above v_max: linear extrapolation

        def bilinear(tab: np.ndarray) -> np.ndarray:
            return (
                tab[i, j] * (1 - a) * (1 - b)
                + tab[i + 1, j] * a * (1 - b)
                + tab[i, j + 1] * (1 - a) * b
                + tab[i + 1, j + 1] * a * b
            )

        dist = bilinear(self.distance)
        tf = bilinear(self.t_fall)
        above = np.maximum(h - cfg.h_max_m, 0.0)
        if np.any(above > 0):
            dxdh = self._dxdh_top[j] * (1 - b) + self._dxdh_top[j + 1] * b
            dtdh = self._dtdh_top[j] * (1 - b) + self._dtdh_top[j + 1] * b
            dist = dist + above * dxdh
            tf = tf + above * dtdh
        return np.maximum(dist, 0.0), np.maximum(tf, 0.0)

    def impact(
        self,
        x: np.ndarray | float,
        y: np.ndarray | float,
        alt_m: np.ndarray | float,
        vx: np.ndarray | float,
        vy: np.ndarray | float,
        wind_x: np.ndarray | float = 0.0,
        wind_y: np.ndarray | float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Impact point (ix, iy) [m, local ENU] and fall time [s] of aircraft at (x, y) [m], altitude
        ``alt_m`` [m above ground], air-relative velocity (vx east, vy north) [m/s], in a uniform wind
        (wind_x east, wind_y north) [m/s]. All arguments broadcast together."""
        x, y, alt, vx, vy, wx, wy = np.broadcast_arrays(
            *(np.asarray(a, dtype=float) for a in (x, y, alt_m, vx, vy, wind_x, wind_y))
        )
        speed = np.hypot(vx, vy)
        dist, tf = self.lookup(alt, speed)
        safe = np.where(speed > 0, speed, 1.0)
        ux = np.where(speed > 0, vx / safe, 0.0)
        uy = np.where(speed > 0, vy / safe, 0.0)
        return x + dist * ux + wx * tf, y + dist * uy + wy * tf, tf


def casualty_probability(
    people: np.ndarray | float, casualty_area_m2: float, bin_area_m2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(P_c, P_p): P_p = clip(A_c/A_bin, 0, 1), P_c = 1 - (1 - P_p)^N for N = ``people`` (>= 0, real)."""
    n = np.asarray(people, dtype=float)
    n = np.maximum(np.where(np.isnan(n), 0.0, n), 0.0)
    if not bin_area_m2 > 0:
        raise ValueError(f"bin_area_m2 must be positive, got {bin_area_m2}")
    p_p = np.full_like(n, min(max(float(casualty_area_m2) / float(bin_area_m2), 0.0), 1.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        p_c = -np.expm1(n * np.log1p(-p_p))  # 1 - (1 - P_p)^N, accurate for small P_p
    p_c = np.where(n > 0, p_c, 0.0)
    return np.clip(p_c, 0.0, 1.0), p_p


def population_penalty(p_c: np.ndarray | float, p_p: np.ndarray | float, b: float = 0.001) -> np.ndarray:
    """δT_population = -log(1 + x/b) / log(1 + 1/b), x = P_c * P_p clipped to [0, 1]; in [-1, 0]."""
    if not b > 0:
        raise ValueError(f"b must be positive, got {b}")
    x = np.clip(np.asarray(p_c, dtype=float) * np.asarray(p_p, dtype=float), 0.0, 1.0)
    return -np.log1p(x / b) / math.log1p(1.0 / b)

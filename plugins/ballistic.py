"""Ballistic descent of a disabled aircraft and the casualty probability at its impact point.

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

The population penalty of the reward that this P_c feeds (δT_population) is a reward term of the core:
``sim_server.core.rewards.population_penalty`` (docs/ground_risk.md#penalty-δt_population).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_server.core.plugin_api import fmax, fmin, jit
from sim_server.core.plugin_api import kernel as K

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
        speed ``speed`` [m/s] (broadcast together); altitude <= 0 gives (0, 0). NaN counts as 0."""
        h, v = np.broadcast_arrays(np.asarray(alt_m, dtype=float), np.asarray(speed, dtype=float))
        shape = h.shape
        h = np.ascontiguousarray(h).reshape(-1)
        v = np.ascontiguousarray(v).reshape(-1)
        dist = np.empty(h.shape)
        tf = np.empty(h.shape)
        _lookup(h, v, self.distance, self.t_fall, self._dxdh_top, self._dtdh_top, self.s_step, self.v_step,
                float(self.config.h_max_m), dist, tf)
        return dist.reshape(shape), tf.reshape(shape)

    def slot_impacts(self, F: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Impact points (ix, iy) [m] of simulation slots ``slots`` if they fell now, from the core's slot
        matrix ``F`` (``SlotState.f``): altitude, air speed along the heading vector (hx, hy), position
        and wind; the same point as :meth:`impact` with fewer operations."""
        s = np.ascontiguousarray(slots, dtype=np.int64)
        ix = np.empty(len(s))
        iy = np.empty(len(s))
        _slot_impacts(F, s, self.distance, self.t_fall, self._dxdh_top, self._dtdh_top, self.s_step, self.v_step,
                      float(self.config.h_max_m), ix, iy)
        return ix, iy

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
    p = person_fraction(casualty_area_m2, bin_area_m2)
    p_c = np.empty(n.shape)
    _casualty(np.ascontiguousarray(n).reshape(-1), log1m(p), p_c.reshape(-1))
    return p_c, np.full_like(n, p)


def log1m(p: float) -> float:
    """log(1 - p) for P_p in [0, 1] (-inf at 1, where a bin's single person is surely hit)."""
    return -math.inf if p >= 1.0 else math.log1p(-p)


def person_fraction(casualty_area_m2: float, bin_area_m2: float) -> float:
    """P_p = clip(A_c / A_bin, 0, 1): the chance that one given person of the bin is inside the casualty area."""
    if not bin_area_m2 > 0:
        raise ValueError(f"bin_area_m2 must be positive, got {bin_area_m2}")
    return min(max(float(casualty_area_m2) / float(bin_area_m2), 0.0), 1.0)


# ====================================================================================== compiled loops


@jit(inline=True)
def _bilinear(tab, i, j, a, b):
    return (tab[i, j] * (1 - a) * (1 - b) + tab[i + 1, j] * a * (1 - b) + tab[i, j + 1] * (1 - a) * b
            + tab[i + 1, j + 1] * a * b)


@jit(inline=True)
def _lookup_at(hh, vv, distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max, above_any):
    """Travel and fall time of one body (NaN altitude or speed counts as 0; above h_max: the table's top
    plus the constant-velocity fall from there, applied when ``above_any``, as the whole batch is)."""
    n_h, n_v = distance.shape
    if hh != hh:
        hh = 0.0
    vv = abs(vv)
    if vv != vv:
        vv = 0.0
    fs = math.sqrt(fmin(fmax(hh, 0.0), h_max)) / s_step
    i = min(int(fs), n_h - 2)
    a = fs - i
    fv = vv / v_step
    j = min(int(fv), n_v - 2)
    b = fv - j  # > 1 above v_max: linear extrapolation
    d = _bilinear(distance, i, j, a, b)
    tf = _bilinear(t_fall, i, j, a, b)
    if above_any:
        above = fmax(hh - h_max, 0.0)
        d = d + above * (dxdh_top[j] * (1 - b) + dxdh_top[j + 1] * b)
        tf = tf + above * (dtdh_top[j] * (1 - b) + dtdh_top[j + 1] * b)
    return fmax(d, 0.0), fmax(tf, 0.0)


@jit
def _lookup(h, v, distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max, out_d, out_t):
    above_any = False
    for k in range(h.size):
        if h[k] - h_max > 0:  # NaN compares false, as the NaN -> 0 altitude would
            above_any = True
            break
    for k in range(h.size):
        out_d[k], out_t[k] = _lookup_at(h[k], v[k], distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max,
                                        above_any)


@jit
def above_table(F, slots, h_max):
    """Whether any of ``slots`` flies above the table (the lookup then adds the fall from h_max to all)."""
    for k in range(slots.size):
        if F[K.ALT, slots[k]] - h_max > 0:
            return True
    return False


@jit(inline=True)
def impact_of_slot(F, s, distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max, above_any):
    """Impact point of slot ``s`` of the core's slot matrix F: the air speed along the heading vector, then
    carried by the wind for the fall time."""
    d, tf = _lookup_at(F[K.ALT, s], F[K.TAS, s], distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max,
                       above_any)
    return F[K.X, s] + d * F[K.HX, s] + F[K.WIND_X, s] * tf, F[K.Y, s] + d * F[K.HY, s] + F[K.WIND_Y, s] * tf


@jit
def _slot_impacts(F, slots, distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max, out_x, out_y):
    above_any = above_table(F, slots, h_max)
    for k in range(slots.size):
        out_x[k], out_y[k] = impact_of_slot(F, slots[k], distance, t_fall, dxdh_top, dtdh_top, s_step, v_step,
                                            h_max, above_any)


@jit(inline=True)
def casualty_of(people, log1m_p):
    """P_c = 1 - (1 - P_p)^N for N = ``people`` (NaN and negatives count as 0), ``log1m_p`` = log1p(-P_p)."""
    x = people
    if x != x:
        x = 0.0
    x = fmax(x, 0.0)
    c = -math.expm1(x * log1m_p) if x > 0 else 0.0  # accurate for small P_p
    return fmin(fmax(c, 0.0), 1.0)


@jit
def _casualty(n, log1m_p, out):
    for k in range(n.size):
        out[k] = casualty_of(n[k], log1m_p)

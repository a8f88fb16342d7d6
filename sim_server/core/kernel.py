"""The compiled hot path of the core: physics substeps, actions, spawns, rewards, hazard fields, observations.

Every function here is a numba ``njit`` loop over the per-slot state that :class:`~sim_server.core.state.
SlotState` keeps in four matrices, one row per field: ``F`` float64, ``I`` int64, ``C`` int8 and ``B``
bool (the row constants below). A kernel call costs about a microsecond whatever it computes, so a decision
step is a handful of calls instead of a few hundred numpy operations; the numpy code it replaced is gone
(docs/design.md, "The compiled kernel").

Numerics: each kernel performs the same floating-point operations in the same order as the numpy
expressions it replaced (no fast-math, no fused multiply-add), so arithmetic, square roots and comparisons
give the same bits. Transcendental functions (exp, sin, cos, expm1, log1p) come from the C library here,
where numpy used its own SIMD versions, and bearings from :func:`atan2_bearing`: those results may differ in
the last bit, which is why the core's numerics version (:data:`NUMERICS`) was raised with this module
(docs/design.md#the-compiled-kernel).

Compiled once: ``cache=True`` writes the machine code next to this file (``__pycache__/*.nbi|*.nbc``), or,
when that folder is read-only, to numba's per-user cache (``~/.cache/numba``); ``NUMBA_CACHE_DIR`` picks
another folder. When no cache folder is writable at all the kernels are compiled in memory at every start
(a warning says so). numba keys the cache on this file (its source and timestamp) only, so every constant
the kernels bake in — the slot layout, mode, action and terminal codes — is declared here or checked here
against its home module at import; the observation and reward-term columns, computed here from the feature
table and REWARD_TERMS, are added to the key (:func:`_sources_stamp`).
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np

# Intel SVML (when icc_rt is installed) would vectorise exp/atan2 with its own last-bit rounding
os.environ.setdefault("NUMBA_DISABLE_INTEL_SVML", "1")

import numba  # noqa: E402

from . import actions as _actions  # noqa: E402
from . import features as _features  # noqa: E402
from . import terminal as _terminal  # noqa: E402
from .reward_terms import REWARD_TERMS  # noqa: E402

log = logging.getLogger(__name__)

NUMERICS = 2
"""Version of the core's floating-point results: 1 = the numpy core (aamcm 0.1), 2 = this kernel (0.2+).
Recordings carry it (``reset`` event, ``numerics``); ``aamcm verify`` refuses another version."""

# ---------------------------------------------------------------------------------------- slot layout
# (name, fill) of every per-slot field, by dtype; the row of field ``name`` is the constant ``NAME``.
F64_FIELDS: tuple[tuple[str, float], ...] = (
    ("free_at", -np.inf),  # sim time the slot landed / ended [s]
    ("x", 0.0),
    ("y", 0.0),
    ("alt", 0.0),
    ("hdg", 0.0),  # [deg] synced from (hx, hy) at every decision boundary
    ("hx", 0.0),  # heading unit vector, east component (physics works on vectors: no trig)
    ("hy", 1.0),  # heading unit vector, north component
    ("cmd_x", 0.0),  # unit vector of hdg_cmd
    ("cmd_y", 1.0),
    ("turn_cos", 1.0),  # cos / sin of the largest heading change in one physics step
    ("turn_sin", 0.0),
    ("wp_x", 0.0),  # the route waypoint being flown to = route_xy[route_i]
    ("wp_y", 0.0),
    ("tgt_x", 0.0),  # the target vertiport's position
    ("tgt_y", 0.0),
    ("tas", 0.0),  # [m/s]
    ("tas_cmd", 0.0),
    ("tas_cruise", 0.0),  # the flight's cruise TAS; tas_cmd drops below it on approach
    ("accel", 0.0),  # [m/s^2]
    ("vmax", 1.0),
    ("vmin", 0.0),
    ("turn_rate", 6.0),  # [deg/s]
    ("accel_max", 1.5),
    ("energy", 0.0),  # [kWh]
    ("power", 0.0),  # [kW] base power x life-cycle factor
    ("fail_t", np.inf),  # sim time of battery failure [s]
    ("turn_cmd", 0.0),  # [deg per decision step]
    ("hdg_cmd", 0.0),
    ("leg_from_x", 0.0),
    ("leg_from_y", 0.0),
    ("wind_x", 0.0),  # [m/s] towards east
    ("wind_y", 0.0),  # [m/s] towards north
    ("p_casualty", 0.0),
    ("p_people", 0.0),
    ("t_spawn", 0.0),
    ("t_end", 0.0),
    ("reward_sum", 0.0),
)
(FREE_AT, X, Y, ALT, HDG, HX, HY, CMD_X, CMD_Y, TURN_COS, TURN_SIN, WP_X, WP_Y, TGT_X, TGT_Y, TAS, TAS_CMD,
 TAS_CRUISE, ACCEL, VMAX, VMIN, TURN_RATE, ACCEL_MAX, ENERGY, POWER, FAIL_T, TURN_CMD, HDG_CMD, LEG_FROM_X,
 LEG_FROM_Y, WIND_X, WIND_Y, P_CASUALTY, P_PEOPLE, T_SPAWN, T_END, REWARD_SUM) = range(37)

I64_FIELDS: tuple[tuple[str, int], ...] = (
    ("ep", 0),
    ("flight", -1),  # global flight-table row being flown, -1 = none
    ("next_flight", -1),  # next row this slot will fly, -1 = none left
    ("vtype", 0),
    ("origin", 0),
    ("destination", 0),
    ("target", 0),  # vertiport currently flown to
    ("route_n", 0),
    ("route_i", 0),
    ("k_spawn", 0),  # decision step of spawn
    ("n_actions", 0),
)
(EP, FLIGHT, NEXT_FLIGHT, VTYPE, ORIGIN, DESTINATION_VP, TARGET, ROUTE_N, ROUTE_I, K_SPAWN, N_ACTIONS) = range(11)

I8_FIELDS: tuple[tuple[str, int], ...] = (
    ("mode", 0),  # MODE_ROUTE / MODE_HEADING
    ("hazard_code", 0),  # this step: 0 clear, 1 within radius, 2 within radius and P_H > beta
    ("terminal", -1),  # terminal state code reached this step, -1 = none
    ("last_action", -1),
)
(MODE, HAZARD_CODE, TERMINAL, LAST_ACTION) = range(4)

BOOL_FIELDS: tuple[tuple[str, bool], ...] = (
    ("active", False),
    ("left_origin", False),
)
(ACTIVE, LEFT_ORIGIN) = range(2)


def _check_layout() -> None:
    g = globals()
    for fields in (F64_FIELDS, I64_FIELDS, I8_FIELDS, BOOL_FIELDS):
        for row, (name, _) in enumerate(fields):
            const = "DESTINATION_VP" if name == "destination" else name.upper()
            if g.get(const) != row:
                raise ImportError(f"kernel layout: constant {const} is not row {row} of field {name!r}")


_check_layout()

# ---------------------------------------------------------------------------------------- baked-in codes
MODE_ROUTE = 0  # follow the route arrays (planned route, or a reroute); state.py re-exports the modes
MODE_HEADING = 1  # hold / turn towards hdg_cmd
UNSET = -1
NO_ACTION = 5
USE_ROUTE = 6
N_ACTION_CODES = 7
DESTINATION, ALTERNATE, DEPARTURE, LOSS_OF_CONTROL, NO_FLY, OUT_OF_ENERGY, WINDOW_END = range(7)
N_WPT = 2
N_THETA = 20


def _check_codes() -> None:
    home = {
        "UNSET": _actions.UNSET,
        "NO_ACTION": _actions.NO_ACTION, "USE_ROUTE": _actions.USE_ROUTE, "N_ACTION_CODES": _actions.N_ACTIONS,
        "DESTINATION": _terminal.DESTINATION, "ALTERNATE": _terminal.ALTERNATE, "DEPARTURE": _terminal.DEPARTURE,
        "LOSS_OF_CONTROL": _terminal.LOSS_OF_CONTROL, "NO_FLY": _terminal.NO_FLY,
        "OUT_OF_ENERGY": _terminal.OUT_OF_ENERGY, "WINDOW_END": _terminal.WINDOW_END,
        "N_WPT": _features.N_WPT, "N_THETA": _features.N_THETA,
    }
    g = globals()
    bad = [k for k, v in home.items() if g[k] != v]
    if bad:
        raise ImportError(f"sim_server.core.kernel bakes in {', '.join(bad)}, which changed in their modules: "
                          f"update them in {__file__} (that also renews the compiled cache)")


# ---------------------------------------------------------------------------------------- observation columns
# Where observe_rows() writes each feature, computed from the feature table (features.py): O_t and V_t, the
# first FIXED_DIM features, sit at the same columns in every layout; h_t repeats one group per vertiport.
def _observation_columns() -> dict[str, int]:
    one, two = _features.observation_layout(1), _features.observation_layout(2)
    ix = one.index
    wpt = one.wpt_slice
    cols = {
        "OBS_HEADING": ix["heading"], "OBS_ALTITUDE": ix["altitude"], "OBS_ACCEL_H": ix["accel_h"],
        "OBS_TAS_H": ix["tas_h"], "OBS_ENERGY": ix["energy"], "OBS_ENERGY_RATE": ix["energy_rate"],
        "OBS_P_CASUALTY": ix["p_casualty"], "OBS_WIND_NORTH": ix["wind_north"], "OBS_WIND_EAST": ix["wind_east"],
        # waypoint group j (0-based) at WPT_STRIDE * j past these
        "OBS_WPT_DX": ix["wpt1_dx"], "OBS_WPT_DY": ix["wpt1_dy"], "OBS_WPT_P_HAZARD": ix["wpt1_p_hazard"],
        "OBS_WPT_DIST_DEST": ix["wpt1_dist_dest"], "WPT_STRIDE": (wpt.stop - wpt.start) // _features.N_WPT,
        "OBS_DEST_BEARING": ix["dest_bearing"], "OBS_DEST_DIST": ix["dest_dist"],
        "OBS_DEST_P_HAZARD": ix["dest_p_hazard"],
        "OBS_RING": ix["ring00_p_hazard"],  # probe j at OBS_RING + j
        "OBS_OWN_P_HAZARD": ix["own_p_hazard"],
        # vertiport v's group at OBS_VP + VP_STRIDE * v, its features at these offsets inside the group
        "OBS_VP": one.vp_slice.start, "VP_STRIDE": int(two.vp_dist[1] - two.vp_dist[0]),
        "VP_DIST": int(one.vp_dist[0]) - one.vp_slice.start, "VP_BEARING": int(one.vp_bearing[0]) - one.vp_slice.start,
        "VP_P_HAZARD": int(one.vp_p_hazard[0]) - one.vp_slice.start,
    }
    # every column of the table is written exactly once by the pattern above, or the table and this disagree
    c = cols
    written = [c[k] for k in ("OBS_HEADING", "OBS_ALTITUDE", "OBS_ACCEL_H", "OBS_TAS_H", "OBS_ENERGY",
                              "OBS_ENERGY_RATE", "OBS_P_CASUALTY", "OBS_WIND_NORTH", "OBS_WIND_EAST",
                              "OBS_DEST_BEARING", "OBS_DEST_DIST", "OBS_DEST_P_HAZARD", "OBS_OWN_P_HAZARD")]
    written += [c[k] + c["WPT_STRIDE"] * w for w in range(_features.N_WPT)
                for k in ("OBS_WPT_DX", "OBS_WPT_DY", "OBS_WPT_P_HAZARD", "OBS_WPT_DIST_DEST")]
    written += [c["OBS_RING"] + j for j in range(_features.N_THETA)]
    written += [c["OBS_VP"] + c["VP_STRIDE"] * v + c[k] for v in range(two.n_vertiports)
                for k in ("VP_DIST", "VP_BEARING", "VP_P_HAZARD")]
    if sorted(written) != list(range(two.dim)):
        raise ImportError("sim_server.core.kernel: the observation columns it writes do not cover the feature "
                          "table once each; update _observation_columns() to the table's order")
    return cols


OBSERVATION_COLUMNS = _observation_columns()
(OBS_HEADING, OBS_ALTITUDE, OBS_ACCEL_H, OBS_TAS_H, OBS_ENERGY, OBS_ENERGY_RATE, OBS_P_CASUALTY, OBS_WIND_NORTH,
 OBS_WIND_EAST, OBS_WPT_DX, OBS_WPT_DY, OBS_WPT_P_HAZARD, OBS_WPT_DIST_DEST, WPT_STRIDE, OBS_DEST_BEARING,
 OBS_DEST_DIST, OBS_DEST_P_HAZARD, OBS_RING, OBS_OWN_P_HAZARD, OBS_VP, VP_STRIDE, VP_DIST, VP_BEARING,
 VP_P_HAZARD) = OBSERVATION_COLUMNS.values()

# columns of the reward terms (StepResult.terms), from REWARD_TERMS
TERM_ENERGY, TERM_HAZARD, TERM_VERTIPORT, TERM_POPULATION, TERM_STEP, TERM_ACTION = (
    REWARD_TERMS.index(name) for name in ("energy", "hazard", "vertiport", "population", "step", "action"))
N_TERMS = len(REWARD_TERMS)

DEG2RAD = math.pi / 180.0  # numpy's radians() multiplies by this constant
RAD2DEG = 180.0 / math.pi  # ... and degrees() by this one
RAD2DEG_F32 = np.float32(180.0 / np.pi)
ENERGY_EPS_KWH = 1e-9  # energy at or below this is empty

# status of advance()
DONE, ARRIVED, EMPTIED = 0, 1, 2
# clock array of a simulation: sim time, next battery failure, next depletion, any aircraft in heading mode
CLOCK_T, CLOCK_FAILURE, CLOCK_EMPTY, CLOCK_ANY_HEADING = range(4)

_OPTIONS = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}
_uncached_warned = False

# ---------------------------------------------------------------------------------------- the disk cache
# numba keys a function's cache on its own source file only, but a compiled kernel contains the code of
# every kernel it calls (inlined or linked, from other files too) and the module constants it read. So
# every function compiled through jit() is keyed on its own file *and* on all of these sources: editing any
# of them recompiles the kernels instead of running stale machine code.
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
KERNEL_SOURCES: tuple[str, ...] = tuple(os.path.join(_ROOT, *p.split("/")) for p in (
    "sim_server/core/kernel.py", "sim_server/core/terminal.py", "sim_server/core/actions.py",
    "sim_server/core/features.py", "plugins/ballistic.py", "plugins/population.py", "plugins/ground_risk.py",
))
_compiled_here: set = set()  # code objects of the functions compiled through jit()


def _sources_stamp() -> str:
    global _SOURCES_STAMP
    if _SOURCES_STAMP is None:
        import hashlib

        h = hashlib.sha256()
        # the columns computed from tables declared elsewhere (the feature table, REWARD_TERMS), whatever
        # file declares them
        h.update(repr(sorted({**OBSERVATION_COLUMNS, "TERMS": REWARD_TERMS}.items())).encode())
        for path in KERNEL_SOURCES:
            try:
                with open(path, "rb") as f:
                    h.update(f.read())
            except OSError:  # a frozen or partial install: key on what there is
                h.update(path.encode())
        _SOURCES_STAMP = h.hexdigest()
    return _SOURCES_STAMP


_SOURCES_STAMP: str | None = None


def _install_cache_locators() -> bool:
    """Put locators first in numba's list that add :func:`_sources_stamp` to the source stamp of the
    functions compiled through jit() (the same folders as numba's own: NUMBA_CACHE_DIR, the source's
    __pycache__, the per-user cache). False when this numba has no such machinery."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    names = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")
    bases = [getattr(caching, n, None) or getattr(caching, "_" + n, None) for n in names]
    if impl is None or None in bases or not isinstance(getattr(impl, "_locator_classes", None), list):
        return False
    ours = []
    for base in bases:
        def stamp(self, _base=base):
            return (_base.get_source_stamp(self), _sources_stamp())

        def from_function(cls, py_func, py_file, _base=base):
            if py_func.__code__ not in _compiled_here:
                return None
            return super(cls, cls).from_function(py_func, py_file)

        ours.append(type(f"Aamcm{base.__name__.lstrip('_')}", (base,),
                         {"get_source_stamp": stamp, "from_function": classmethod(from_function),
                          "__module__": __name__}))
    impl._locator_classes[:0] = ours
    return True


if not _install_cache_locators():  # pragma: no cover
    log.warning("this numba has no cache locators to extend: after editing %s, clear the __pycache__ folders "
                "(numba would keep running the kernels compiled before)", ", ".join(KERNEL_SOURCES))


def jit(fn=None, *, inline: bool = False):
    """Compile ``fn`` like the core's kernels (numba ``njit``, cached on disk; in memory only when no cache
    folder is writable). Plugins use it for their own hot loops. ``inline=True`` for small helpers: numba
    then inlines them into their callers, which lets the loops around them vectorise (a call between two
    separately compiled functions is a real call)."""
    if fn is None:
        return lambda f: jit(f, inline=inline)
    global _uncached_warned
    opts = {**_OPTIONS, "inline": "always"} if inline else _OPTIONS
    _compiled_here.add(fn.__code__)
    try:
        return numba.njit(**opts)(fn)
    except RuntimeError as e:  # "cannot cache function ...: no locator available"
        if not _uncached_warned:
            log.warning("numba cannot cache the core kernels (%s); they compile at every start. Set "
                        "NUMBA_CACHE_DIR to a writable folder to keep them.", e)
            _uncached_warned = True
        return numba.njit(**{**opts, "cache": False})(fn)


# ====================================================================================== numpy semantics


@jit(inline=True)
def fmax(a, b):
    """np.maximum of two floats (NaN propagates; a tie keeps ``a``, which matters for signed zeros)."""
    return a if (a >= b or a != a) else b


@jit(inline=True)
def fmin(a, b):
    """np.minimum of two floats."""
    return a if (a <= b or a != a) else b


# Cephes' atan (double): a rational approximation on [0, 0.66] after reducing |t| > 0.66 by pi/4
_ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
           -1.228866684490136173410e2, -6.485021904942025371773e1)
_ATAN_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
           4.853903996359136964868e2, 1.945506571482613964425e2)
_P0, _P1, _P2, _P3, _P4 = _ATAN_P
_Q0, _Q1, _Q2, _Q3, _Q4 = _ATAN_Q
_MOREBITS = 6.123233995736765886130e-17  # pi/4 - double(pi/4)
EXP_ZERO_BELOW = -750.0  # exp(x) is exactly +0.0 in double for x below this


@jit(inline=True)
def atan2_bearing(y, x):
    """atan2(y, x) [rad] in double with basic IEEE arithmetic only (no branches, so loops over it
    vectorise, and no libm, so every CPU gives the same bits): relative error below 2e-16, so rounded to
    float32 it is the correctly rounded float32 atan2 of float32 arguments (checked on 4 million random
    pairs in tests/core/test_kernel.py). IEEE signed zeros as atan2: (+-0, +0) -> +-0, (+-0, -0) -> +-pi."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    red = num > 0.66 * den  # atan(t) = pi/4 + atan((t - 1) / (t + 1)), t = num / den, in one division
    u = (num - den) / (num + den) if red else num / den
    u = 0.0 if den == 0.0 else u
    z = u * u
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    r = u * (z * p / q) + u
    r = (math.pi / 4 + (r + 0.5 * _MOREBITS)) if red else r
    r = (math.pi / 2 - r) if swap else r
    neg_x = x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0)
    r = (math.pi - r) if neg_x else r
    return math.copysign(r, y)


# ====================================================================================== headings


@jit
def set_heading(F, slots, deg, hdg_row, x_row, y_row):
    """F[hdg_row] = deg % 360 and its unit vector (sin, cos) into rows x_row, y_row, for ``slots``."""
    for i in range(slots.size):
        s = slots[i]
        h = deg[i] % 360.0
        F[hdg_row, s] = h
        r = h * DEG2RAD
        F[x_row, s] = math.sin(r)
        F[y_row, s] = math.cos(r)


@jit(inline=True)
def _set_heading_cmd(F, s, deg):
    h = deg % 360.0
    F[HDG_CMD, s] = h
    r = h * DEG2RAD
    F[CMD_X, s] = math.sin(r)
    F[CMD_Y, s] = math.cos(r)


@jit
def set_turn_limits(F, slots, dt):
    """cos / sin of the largest heading change in one physics step of ``dt`` s, for ``slots``."""
    for i in range(slots.size):
        s = slots[i]
        r = (F[TURN_RATE, s] * dt) * DEG2RAD
        F[TURN_COS, s] = math.cos(r)
        F[TURN_SIN, s] = math.sin(r)


@jit
def sync_waypoint(F, I, route_xy, slots):
    for i in range(slots.size):
        s = slots[i]
        F[WP_X, s] = route_xy[s, I[ROUTE_I, s], 0]
        F[WP_Y, s] = route_xy[s, I[ROUTE_I, s], 1]


# ====================================================================================== actions


@jit
def actions_in_range(a):
    """Whether every action is in UNSET .. N_ACTION_CODES - 1."""
    for i in range(a.size):
        if a[i] < UNSET or a[i] >= N_ACTION_CODES:
            return False
    return True


@jit
def _rejoin_route(F, I, C, route_xy, s):
    """use_route: fly to the nearest remaining waypoint of the route and follow it from there."""
    best = np.inf
    bi = 0
    ri, rn = I[ROUTE_I, s], I[ROUTE_N, s]
    x, y = F[X, s], F[Y, s]
    for w in range(route_xy.shape[1]):
        d = math.hypot(route_xy[s, w, 0] - x, route_xy[s, w, 1] - y) if (w >= ri and w < rn) else np.inf
        if d < best:
            best = d
            bi = w
    I[ROUTE_I, s] = bi
    C[MODE, s] = MODE_ROUTE
    F[LEG_FROM_X, s] = x
    F[LEG_FROM_Y, s] = y
    F[WP_X, s] = route_xy[s, bi, 0]
    F[WP_Y, s] = route_xy[s, bi, 1]


@jit
def apply_actions(F, I, C, B, route_xy, a, turn_deg):
    """One decision's discrete actions ``a`` (S,) in -1..6; idle slots get UNSET. A turn is re-applied every
    step until another action; a held heading keeps its target."""
    for s in range(a.size):
        v = a[s] if B[ACTIVE, s] else UNSET
        C[LAST_ACTION, s] = v
        turn = v >= 0 and v < NO_ACTION
        if turn:
            C[MODE, s] = MODE_HEADING
            F[TURN_CMD, s] = turn_deg[v]
            I[N_ACTIONS, s] += 1
        elif v == USE_ROUTE and C[MODE, s] == MODE_HEADING:
            _rejoin_route(F, I, C, route_xy, s)
            I[N_ACTIONS, s] += 1
        if turn or (C[MODE, s] == MODE_HEADING and F[TURN_CMD, s] != 0.0):
            _set_heading_cmd(F, s, F[HDG, s] + F[TURN_CMD, s])


# ====================================================================================== physics


@jit
def energy_clock(F, B, clock, dt):
    """Earliest battery failure and earliest depletion of the flying aircraft: the physics checks energy only
    when one is due (energy falls linearly, so the time is exact)."""
    t = clock[CLOCK_T]
    nf = np.inf
    te = np.inf
    for s in range(B.shape[1]):
        if B[ACTIVE, s]:
            if F[FAIL_T, s] < nf:
                nf = F[FAIL_T, s]
            v = t + F[ENERGY, s] / fmax(F[POWER, s], 1e-12) * 3600.0
            if v < te:
                te = v
    clock[CLOCK_FAILURE] = nf
    # the step that reaches E = 0 is the one at or just after t_empty (float drift: allow 1e-6 s)
    clock[CLOCK_EMPTY] = math.floor(te / dt - 1e-6) * dt


@jit
def prepare(F, I, C, B, vp_xy, clock, capture_margin, d_goal):
    """Before the substeps of a decision step: approach speeds on final legs (slow down just enough that the
    turn circle reaches the vertiport: no orbiting), whether any slot flies a heading, and who has left the
    d_goal circle of its departure vertiport (none can leave it and come back within one interval)."""
    any_heading = False
    dg2 = d_goal * d_goal
    for s in range(B.shape[1]):
        if not B[ACTIVE, s]:  # idle slots are not flown (see advance)
            continue
        if C[MODE, s] == MODE_ROUTE and I[ROUTE_I, s] >= I[ROUTE_N, s] - 1:
            ex = F[TGT_X, s] - F[X, s]
            ey = F[TGT_Y, s] - F[Y, s]
            d = math.sqrt(ex * ex + ey * ey)
            sin_b = abs(F[HX, s] * ey - F[HY, s] * ex) / fmax(d, 1e-9)
            omega = F[TURN_RATE, s] * DEG2RAD
            v_capture = capture_margin * omega * d / fmax(2.0 * sin_b, 1e-9)
            F[TAS_CMD, s] = fmax(fmin(F[TAS_CRUISE, s], v_capture), F[VMIN, s])
        else:
            F[TAS_CMD, s] = F[TAS_CRUISE, s]
        if C[MODE, s] == MODE_HEADING:
            any_heading = True
        if not B[LEFT_ORIGIN, s]:
            o = I[ORIGIN, s]
            ox = F[X, s] - vp_xy[o, 0]
            oy = F[Y, s] - vp_xy[o, 1]
            if ox * ox + oy * oy > dg2:
                B[LEFT_ORIGIN, s] = True
    clock[CLOCK_ANY_HEADING] = 1.0 if any_heading else 0.0


@jit
def _motion(F, I, C, B, route_xy, flown, dt, windy):
    """One physics step of the slots ``flown`` in this decision step: steer (turn-rate-limited rotation of
    the heading vector), speed, position with wind, waypoint switch, energy. A flight that ended earlier in
    the step steers on but does not move (its final observation sees that heading)."""
    inv_dt = 1.0 / dt
    two_dt = 2.0 * dt
    e_dt = dt / 3600.0
    for s in range(B.shape[1]):
        if not flown[s]:
            continue
        act = 1.0 if B[ACTIVE, s] else 0.0
        tx = F[WP_X, s]
        ty = F[WP_Y, s]
        x = F[X, s]
        y = F[Y, s]
        dx = tx - x
        dy = ty - y
        d2 = dx * dx + dy * dy
        inv = 1.0 / math.sqrt(fmax(d2, 1e-12))
        ax = dx * inv
        ay = dy * inv
        wx = F[WIND_X, s]
        wy = F[WIND_Y, s]
        tas = F[TAS, s]
        if windy:  # crab: air heading whose sum with the wind lies along the desired track
            sn = fmin(fmax((wy * ax - wx * ay) / fmax(tas, 0.1), -1.0), 1.0)
            cs = math.sqrt(1.0 - sn * sn)
            ax, ay = cs * ax + sn * ay, cs * ay - sn * ax
        on_route = C[MODE, s] == MODE_ROUTE
        if not on_route:
            ax = F[CMD_X, s]
            ay = F[CMD_Y, s]
        hx = F[HX, s]
        hy = F[HY, s]
        tc = F[TURN_COS, s]
        sgn = F[TURN_SIN, s] if hx * ay - hy * ax >= 0.0 else -F[TURN_SIN, s]  # + = counter-clockwise
        if hx * ax + hy * ay >= tc:  # reachable within one step's turn
            nhx = ax
            nhy = ay
        else:
            nhx = hx * tc - hy * sgn
            nhy = hx * sgn + hy * tc
        F[HX, s] = nhx
        F[HY, s] = nhy
        am = F[ACCEL_MAX, s]
        acc = fmin(fmax((F[TAS_CMD, s] - tas) * inv_dt, -am), am) * act
        F[ACCEL, s] = acc
        tas = tas + acc * dt
        F[TAS, s] = tas
        adt = act * dt
        sdt = tas * adt
        x = x + sdt * nhx
        y = y + sdt * nhy
        if windy:
            x = x + wx * adt
            y = y + wy * adt
        F[X, s] = x
        F[Y, s] = y
        # waypoint passed: close to it, or beyond it along the leg flown
        beyond = (x - tx) * (tx - F[LEG_FROM_X, s]) + (y - ty) * (ty - F[LEG_FROM_Y, s]) > 0
        reach = fmax(two_dt * tas, 150.0)
        if ((beyond or d2 < reach * reach) and on_route and act > 0.0
                and I[ROUTE_I, s] < I[ROUTE_N, s] - 1):
            F[LEG_FROM_X, s] = tx
            F[LEG_FROM_Y, s] = ty
            i = I[ROUTE_I, s] + 1
            I[ROUTE_I, s] = i
            F[WP_X, s] = route_xy[s, i, 0]
            F[WP_Y, s] = route_xy[s, i, 1]
        F[ENERGY, s] = F[ENERGY, s] - F[POWER, s] * (act * e_dt)


@jit
def _arrivals(F, I, C, B, vp_xy, d_goal, any_heading, ev_slot, ev_code):
    """Aircraft within d_goal of their target (of their departure vertiport only once they left it); one off
    its route (heading actions) lands at whichever vertiport it comes within d_goal of. Sets the target to
    the vertiport reached and lists (slot, terminal code); returns how many."""
    dg2 = d_goal * d_goal
    nv = vp_xy.shape[0]
    n = 0
    for s in range(B.shape[1]):
        if not B[ACTIVE, s]:
            continue
        ex = F[X, s] - F[TGT_X, s]
        ey = F[Y, s] - F[TGT_Y, s]
        vp = I[TARGET, s]
        o = I[ORIGIN, s]
        reach = ex * ex + ey * ey < dg2 and (vp != o or B[LEFT_ORIGIN, s])
        if not reach and any_heading and C[MODE, s] == MODE_HEADING:
            best = np.inf
            bi = 0
            for v in range(nv):
                vx = F[X, s] - vp_xy[v, 0]
                vy = F[Y, s] - vp_xy[v, 1]
                d2 = vx * vx + vy * vy  # squared distances: hypot is several times slower
                if v == o and not B[LEFT_ORIGIN, s]:
                    d2 = np.inf
                if d2 < best:
                    best = d2
                    bi = v
            if best < dg2:
                vp = bi
                reach = True
        if reach:
            if vp == I[DESTINATION_VP, s]:
                code = DESTINATION
            elif vp == o:
                code = DEPARTURE
            else:
                code = ALTERNATE
            I[TARGET, s] = vp
            F[TGT_X, s] = vp_xy[vp, 0]
            F[TGT_Y, s] = vp_xy[vp, 1]
            ev_slot[n] = s
            ev_code[n] = code
            n += 1
    return n


@jit(inline=True)
def wrap360(a):
    """``a % 360.0`` (Python's modulo: the sign of the divisor) for |a| < 360, without fmod."""
    return a + 360.0 if a < 0.0 else (0.0 if a == 0.0 else a)


@jit
def _sync_heading(F):
    """hdg [deg] from the heading vectors of every slot (once per decision step), renormalising float drift."""
    hxs = F[HX]
    hys = F[HY]
    hdg = F[HDG]
    for s in range(hxs.size):  # vectorises
        hx = hxs[s]
        hy = hys[s]
        n = 1.0 / math.sqrt(hx * hx + hy * hy)
        hx = hx * n
        hy = hy * n
        hxs[s] = hx
        hys[s] = hy
        hdg[s] = wrap360(atan2_bearing(hx, hy) * RAD2DEG)


@jit
def advance(F, I, C, B, route_xy, vp_xy, flown, clock, j, j_end, n_sub, resume, dt, windy, d_goal, notify,
            ev_slot, ev_code):
    """Physics substeps ``j`` .. ``j_end`` - 1 of a decision step of ``n_sub``, until one ends flights that a
    plugin wants to hear of (``notify[code]``); flights ending with other codes are ended here.
    ``flown``: the slots flying when the step began (the others wait for their next departure, which
    comes after the substeps: they are not moved).

    Returns ``(status, j, n)``: DONE (the substeps ran; after the last one of the step the headings are
    synced), ARRIVED (substep j's arrivals: ``n`` slots and codes in ``ev_slot``/``ev_code``; terminate them,
    then call again with ``resume=True`` for the rest of substep j) or EMPTIED (out of energy in substep j:
    terminate them, renew the energy clock, call again from j + 1). :func:`prepare` starts the step."""
    any_heading = clock[CLOCK_ANY_HEADING] != 0.0
    n_slots = B.shape[1]
    while j < j_end:
        if not resume:
            _motion(F, I, C, B, route_xy, flown, dt, windy)
            t = clock[CLOCK_T] + dt
            clock[CLOCK_T] = t
            if t >= clock[CLOCK_FAILURE]:
                nf = np.inf
                for s in range(n_slots):
                    if B[ACTIVE, s]:
                        if t >= F[FAIL_T, s]:
                            F[ENERGY, s] = 0.0
                        elif F[FAIL_T, s] < nf:
                            nf = F[FAIL_T, s]
                clock[CLOCK_FAILURE] = nf
                clock[CLOCK_EMPTY] = t  # the failed batteries are empty now
            n = _arrivals(F, I, C, B, vp_xy, d_goal, any_heading, ev_slot, ev_code)
            if n:
                n = _end_quietly(F, C, B, ev_slot, ev_code, n, t, notify)
                if n:
                    return ARRIVED, j, n
        resume = False
        t = clock[CLOCK_T]
        if t >= clock[CLOCK_EMPTY]:
            n = 0
            for s in range(n_slots):
                if B[ACTIVE, s] and F[ENERGY, s] <= ENERGY_EPS_KWH:
                    F[ENERGY, s] = 0.0
                    ev_slot[n] = s
                    ev_code[n] = OUT_OF_ENERGY
                    n += 1
            if n:
                if notify[OUT_OF_ENERGY]:
                    return EMPTIED, j, n
                terminate(F, C, B, ev_slot[:n], ev_code[:n], t)
            energy_clock(F, B, clock, dt)
        j += 1
    if j >= n_sub:
        _sync_heading(F)
    return DONE, j, 0


@jit
def _end_quietly(F, C, B, ev_slot, ev_code, n, t, notify):
    """End the listed flights whose code no plugin wants to hear of; keep the others listed (in order)."""
    m = 0
    for k in range(n):
        s = ev_slot[k]
        code = ev_code[k]
        if notify[code]:
            ev_slot[m] = s
            ev_code[m] = code
            m += 1
        else:
            _end(F, C, B, s, code, t)
    return m


@jit(inline=True)
def _end(F, C, B, s, code, t):
    """The core's part of ending the flight of slot s: idle from now on, its terminal code and time."""
    B[ACTIVE, s] = False
    C[TERMINAL, s] = code
    F[T_END, s] = t
    F[TAS_CMD, s] = F[TAS, s]
    F[TAS_CRUISE, s] = F[TAS, s]


@jit
def terminate(F, C, B, slots, codes, t):
    """End the flights of ``slots`` (those still flying) with ``codes`` at sim time ``t``; the flying ones
    are compacted to the front of ``slots``/``codes``; returns how many."""
    n = 0
    for i in range(slots.size):
        s = slots[i]
        if not B[ACTIVE, s]:
            continue
        _end(F, C, B, s, codes[i], t)
        slots[n] = s
        codes[n] = codes[i]
        n += 1
    return n


# ====================================================================================== spawning


@jit
def spawn_due(F, I, B, departure_s, done, t, turnaround_s, out):
    """Idle slots whose next flight is due now (turnaround done, window open) into ``out``; how many."""
    n = 0
    for s in range(B.shape[1]):
        f = I[NEXT_FLIGHT, s]
        if B[ACTIVE, s] or f < 0:
            continue
        if departure_s[f] <= t and F[FREE_AT, s] + turnaround_s <= t and not done[I[EP, s]]:
            out[n] = s
            n += 1
    return n


@jit
def spawn(F, I, C, B, route_xy, route_rem, slots, flights, flight_next, origin, destination, vtype, lane,
          initial_tas, cruise_tas, energy_kwh, life_cycle, fail_after_s, vp_xy, lane_alt, vmax, vmin, turn_rate,
          accel_max, routes_xy, routes_rem, routes_n, t, k, dt, base_power_kw):
    """Slots ``slots`` depart on flight-table rows ``flights`` now: the state of a fresh flight on its
    planned route, heading for its first waypoint."""
    w = routes_xy.shape[2]
    for i in range(slots.size):
        s = slots[i]
        f = flights[i]
        o = origin[f]
        d = destination[f]
        vt = vtype[f]
        B[ACTIVE, s] = True
        I[FLIGHT, s] = f
        I[NEXT_FLIGHT, s] = flight_next[f]
        x = vp_xy[o, 0]
        y = vp_xy[o, 1]
        F[X, s] = x
        F[Y, s] = y
        F[ALT, s] = lane_alt[lane[f]]
        F[TAS, s] = initial_tas[f]
        F[TAS_CMD, s] = cruise_tas[f]
        F[TAS_CRUISE, s] = cruise_tas[f]
        F[ACCEL, s] = 0.0
        I[VTYPE, s] = vt
        F[VMAX, s] = vmax[vt]
        F[VMIN, s] = vmin[vt]
        F[TURN_RATE, s] = turn_rate[vt]
        F[ACCEL_MAX, s] = accel_max[vt]
        F[ENERGY, s] = energy_kwh[f]
        F[POWER, s] = base_power_kw * life_cycle[f]
        F[FAIL_T, s] = t + fail_after_s[f]
        C[MODE, s] = MODE_ROUTE
        F[TURN_CMD, s] = 0.0
        I[ORIGIN, s] = o
        I[DESTINATION_VP, s] = d
        I[TARGET, s] = d
        F[TGT_X, s] = vp_xy[d, 0]
        F[TGT_Y, s] = vp_xy[d, 1]
        r = (F[TURN_RATE, s] * dt) * DEG2RAD
        F[TURN_COS, s] = math.cos(r)
        F[TURN_SIN, s] = math.sin(r)
        B[LEFT_ORIGIN, s] = False
        F[T_SPAWN, s] = t
        I[K_SPAWN, s] = k
        I[N_ACTIONS, s] = 0
        F[REWARD_SUM, s] = 0.0
        F[P_CASUALTY, s] = 0.0
        F[P_PEOPLE, s] = 0.0
        C[TERMINAL, s] = -1
        C[HAZARD_CODE, s] = 0
        C[LAST_ACTION, s] = UNSET
        route_xy[s] = 0.0
        route_rem[s] = 0.0
        for p in range(w):
            route_xy[s, p, 0] = routes_xy[o, d, p, 0]
            route_xy[s, p, 1] = routes_xy[o, d, p, 1]
            route_rem[s, p] = routes_rem[o, d, p]
        I[ROUTE_N, s] = routes_n[o, d]
        I[ROUTE_I, s] = 0
        F[LEG_FROM_X, s] = x
        F[LEG_FROM_Y, s] = y
        F[WP_X, s] = route_xy[s, 0, 0]
        F[WP_Y, s] = route_xy[s, 0, 1]
        # heading for the first waypoint (a compass bearing in [0, 360))
        h = wrap360(atan2_bearing(route_xy[s, 0, 0] - x, route_xy[s, 0, 1] - y) * RAD2DEG)
        h = h % 360.0  # set_heading's own wrap (360.0 itself becomes 0)
        F[HDG, s] = h
        r = h * DEG2RAD
        F[HX, s] = math.sin(r)
        F[HY, s] = math.cos(r)
        _set_heading_cmd(F, s, h)


# ====================================================================================== rewards

# The RewardConfig fields of reward_terms()'s ``values`` array, in its order (the constants index it) ...
REWARD_VALUES = ("energy_depleted", "energy_low", "energy_low_kwh", "hazard_triggered", "hazard_near",
                 "vertiport_destination", "vertiport_alternate", "delta_p_max", "step", "d_max_m", "action_penalty")
(RW_ENERGY_DEPLETED, RW_ENERGY_LOW, RW_ENERGY_LOW_KWH, RW_HAZARD_TRIGGERED, RW_HAZARD_NEAR, RW_VP_DESTINATION,
 RW_VP_ALTERNATE, RW_DELTA_P_MAX, RW_STEP, RW_D_MAX, RW_ACTION) = range(len(REWARD_VALUES))
# ... and the switches of the ``use`` array
REWARD_SWITCHES = ("use_energy", "use_hazard", "use_vertiport", "use_population", "use_population_step", "use_step",
                   "use_action")
(USE_ENERGY, USE_HAZARD, USE_VERTIPORT, USE_POPULATION, USE_POPULATION_STEP, USE_STEP, USE_ACTION) = range(
    len(REWARD_SWITCHES))


@jit
def reward_terms(F, I, C, B, acted, rerouted, vp_xy, values, use, home_value, fall_value, terms, reward):
    """The reward terms (S, N_TERMS) of the step just flown and their sum, added to each slot's return.

    ``home_value``: the vertiport term of slots that returned to their departure vertiport, and
    ``fall_value``: the population term of slots that ran out of energy (both computed by the caller, for
    those rare rows only)."""
    n_slots = B.shape[1]
    anyone = False
    for s in range(n_slots):
        if acted[s]:
            anyone = True
            break
    if not anyone:
        for s in range(n_slots):
            for c in range(terms.shape[1]):
                terms[s, c] = 0.0
            reward[s] = 0.0
            F[REWARD_SUM, s] = F[REWARD_SUM, s] + 0.0
        return
    for s in range(n_slots):
        code = C[TERMINAL, s]
        a = acted[s]
        af = 1.0 if a else 0.0
        t0 = 0.0
        if use[USE_ENERGY]:
            e = F[ENERGY, s]
            if code == OUT_OF_ENERGY:
                t0 = values[RW_ENERGY_DEPLETED]
            elif a and e > 0 and e < values[RW_ENERGY_LOW_KWH]:
                t0 = values[RW_ENERGY_LOW]
        t1 = 0.0
        if use[USE_HAZARD]:
            hc = C[HAZARD_CODE, s]
            v = values[RW_HAZARD_TRIGGERED] if hc == 2 else (values[RW_HAZARD_NEAR] if hc == 1 else 0.0)
            t1 = v * af
        t2 = 0.0
        if use[USE_VERTIPORT]:
            if code == DESTINATION:
                t2 = values[RW_VP_DESTINATION]
            elif code == ALTERNATE:
                t2 = values[RW_VP_ALTERNATE]
            elif code == DEPARTURE:
                t2 = home_value[s]
        t3 = 0.0
        if use[USE_POPULATION] and code == OUT_OF_ENERGY:
            t3 = fall_value[s]
        if use[USE_POPULATION_STEP]:
            m = 1.0 if (a and code < 0) else 0.0
            t3 = t3 + values[RW_DELTA_P_MAX] * F[P_CASUALTY, s] * m
        t4 = 0.0
        if use[USE_STEP] and not a:
            t4 = values[RW_STEP] * 0.0  # what the product below gives for a row that did not fly
        elif use[USE_STEP]:
            tg = I[TARGET, s]
            ex = vp_xy[tg, 0] - F[X, s]
            ey = vp_xy[tg, 1] - F[Y, s]
            rho = math.sqrt(ex * ex + ey * ey)
            dmax = values[RW_D_MAX]
            # = delta_step * e^-4 beyond d_max
            t4 = values[RW_STEP] * math.exp(-4.0 * fmin(rho, dmax) / dmax) * af
        t5 = 0.0
        if use[USE_ACTION]:
            la = C[LAST_ACTION, s]
            pen = (la >= 0 and la < NO_ACTION) or rerouted[s]
            t5 = values[RW_ACTION] * (1.0 if (pen and a) else 0.0)
        terms[s, TERM_ENERGY] = t0
        terms[s, TERM_HAZARD] = t1
        terms[s, TERM_VERTIPORT] = t2
        terms[s, TERM_POPULATION] = t3
        terms[s, TERM_STEP] = t4
        terms[s, TERM_ACTION] = t5
        r = terms[s, 0]  # numpy's sum along a row: left to right, in column order
        for c in range(1, N_TERMS):
            r = r + terms[s, c]
        reward[s] = r
        F[REWARD_SUM, s] = F[REWARD_SUM, s] + r


# ====================================================================================== hazard fields


@jit
def live_columns(on, kind, want):
    """Hazard columns switched on (of kind ``want``, or any kind when ``want`` < 0) in some episode."""
    nb, nh = on.shape
    cols = np.empty(nh, np.int64)
    n = 0
    for h in range(nh):
        for b in range(nb):
            if on[b, h] and (want < 0 or kind[b, h] == want):
                cols[n] = h
                n += 1
                break
    return cols[:n]


@jit(inline=True)
def field_at(hz_xy, hz_sigma, on, kind, want, cols, b, px, py):
    """max over episode b's hazards (columns ``cols``; of kind ``want``, or all when < 0) of
    P_H = exp(-d^2 / (2 sigma^2)) at (px, py); 0 without hazards."""
    val = 0.0
    for c in range(cols.size):
        h = cols[c]
        live = on[b, h] and (want < 0 or kind[b, h] == want)
        sg = hz_sigma[b, h]
        inv = -0.5 / (sg * sg)
        dx = px - hz_xy[b, h, 0]
        dy = py - hz_xy[b, h, 1]
        arg = (dx * dx + dy * dy) * inv
        e = (math.exp(arg) if arg >= EXP_ZERO_BELOW else 0.0) * (1.0 if live else 0.0)
        val = e if c == 0 else fmax(val, e)
    return val


@jit
def field_points(hz_xy, hz_sigma, on, kind, want, ep, px, py, out):
    """P_H at points (px, py) (S, K) of episodes ``ep`` (S,) into ``out`` (S, K)."""
    cols = live_columns(on, kind, want)
    for i in range(px.shape[0]):
        b = ep[i]
        for j in range(px.shape[1]):
            out[i, j] = field_at(hz_xy, hz_sigma, on, kind, want, cols, b, px[i, j], py[i, j])


@jit(inline=True)
def _near(hz_xy, hz_sigma, on, kind, want, cols, b, x, y, radius, sigmas):
    """Whether (x, y) is within ``radius`` (+ ``sigmas`` spreads) of a live hazard of episode b."""
    for c in range(cols.size):
        h = cols[c]
        if not on[b, h] or (want >= 0 and kind[b, h] != want):
            continue
        lim = radius + sigmas * hz_sigma[b, h]
        ex = x - hz_xy[b, h, 0]
        ey = y - hz_xy[b, h, 1]
        if ex * ex + ey * ey < lim * lim:
            return True
    return False


@jit
def near_points(hz_xy, hz_sigma, on, kind, ep, x, y, radius, sigmas, out):
    """Indices of the points (x, y) (S,) within radius + sigmas * sigma of a hazard of their episode."""
    cols = live_columns(on, kind, -1)
    n = 0
    if cols.size == 0:
        return 0
    for i in range(x.size):
        if _near(hz_xy, hz_sigma, on, kind, -1, cols, ep[i], x[i], y[i], radius, sigmas):
            out[n] = i
            n += 1
    return n


@jit
def hazard_check(F, I, C, B, hz_xy, hz_sigma, on, kind, want, radius, draws, scale, hits):
    """Flying aircraft within ``radius`` of a hazard of kind ``want``: their hazard code becomes at least 1,
    and 2 where P_H of that kind exceeds the threshold — |draws[s]| * scale (a half-normal draw per slot)
    or, without draws, ``scale`` itself. The slots over the threshold go to ``hits``; returns how many."""
    cols = live_columns(on, kind, want)
    n = 0
    if cols.size == 0:
        return 0
    r2 = radius * radius
    use_draws = draws.size > 0
    for s in range(B.shape[1]):
        if not B[ACTIVE, s]:
            continue
        b = I[EP, s]
        x = F[X, s]
        y = F[Y, s]
        near = False
        for c in range(cols.size):
            h = cols[c]
            if on[b, h] and kind[b, h] == want:
                ex = x - hz_xy[b, h, 0]
                ey = y - hz_xy[b, h, 1]
                if ex * ex + ey * ey < r2:
                    near = True
                    break
        if not near:
            continue
        ph = field_at(hz_xy, hz_sigma, on, kind, want, cols, b, x, y)
        if C[HAZARD_CODE, s] < 1:
            C[HAZARD_CODE, s] = 1
        th = abs(draws[s]) * scale if use_draws else scale
        if ph > th:
            C[HAZARD_CODE, s] = 2
            hits[n] = s
            n += 1
    return n


# ====================================================================================== observation


@jit
def zero_idle_rows(B, out):
    """Zero the rows of ``out`` (S, D) of idle slots (the observation has zeros there)."""
    for s in range(B.shape[1]):
        if not B[ACTIVE, s]:
            for k in range(out.shape[1]):
                out[s, k] = 0.0


@jit
def observe_rows(F, I, B, route_xy, route_rem, slots, rows, vp_x32, vp_y32, vp_ph, hz_xy, hz_sigma, on, kind,
                 r_field, cutoff_sigmas, ring_sin, ring_cos, out):
    """The raw observations of ``slots`` into rows ``rows`` of ``out`` (., D), in the order of features.NAMES.

    Float32 where the numpy core was: positions within a metro region keep millimetre precision. Ring
    and ownship probes are evaluated only for aircraft within r_field + cutoff_sigmas spreads of some
    hazard (P_H beyond is below 1e-21 and taken as 0)."""
    f32 = np.float32
    cols = live_columns(on, kind, -1)
    nv = vp_ph.shape[1]
    nv_pad = vp_x32.size  # padded to whole SIMD vectors by the caller
    n_theta = ring_sin.size
    dist = np.empty(nv_pad, np.float32)
    rel = np.empty(nv_pad, np.float32)
    for i in range(slots.size):
        s = slots[i]
        b = I[EP, s]
        x = F[X, s]
        y = F[Y, s]
        o = out[rows[i]]
        o[OBS_HEADING] = f32(F[HDG, s])
        o[OBS_ALTITUDE] = F[ALT, s]
        o[OBS_ACCEL_H] = F[ACCEL, s]
        o[OBS_TAS_H] = F[TAS, s]
        o[OBS_ENERGY] = F[ENERGY, s]
        o[OBS_ENERGY_RATE] = F[POWER, s] * (1.0 / 3600.0)
        o[OBS_P_CASUALTY] = F[P_CASUALTY, s]
        o[OBS_WIND_NORTH] = F[WIND_Y, s]
        o[OBS_WIND_EAST] = F[WIND_X, s]
        # next N_WPT route waypoints (the last one repeated past the end of the route)
        last = I[ROUTE_N, s] - 1
        if last < 0:
            last = 0
        for w in range(N_WPT):
            j = I[ROUTE_I, s] + w
            if j > last:
                j = last
            wx = route_xy[s, j, 0]
            wy = route_xy[s, j, 1]
            g = WPT_STRIDE * w
            o[OBS_WPT_DX + g] = wx - x
            o[OBS_WPT_DY + g] = wy - y
            o[OBS_WPT_P_HAZARD + g] = field_at(hz_xy, hz_sigma, on, kind, -1, cols, b, wx, wy)
            o[OBS_WPT_DIST_DEST + g] = route_rem[s, j]
        # the ring (absolute bearings 0, 18, ... deg) and ownship
        if cols.size and _near(hz_xy, hz_sigma, on, kind, -1, cols, b, x, y, r_field, cutoff_sigmas):
            for j in range(n_theta):
                o[OBS_RING + j] = field_at(hz_xy, hz_sigma, on, kind, -1, cols, b, x + r_field * ring_sin[j],
                                           y + r_field * ring_cos[j])
            o[OBS_OWN_P_HAZARD] = field_at(hz_xy, hz_sigma, on, kind, -1, cols, b, x, y)
        else:
            for j in range(n_theta):
                o[OBS_RING + j] = 0.0
            o[OBS_OWN_P_HAZARD] = 0.0
        # every vertiport: distance, bearing relative to the heading (clockwise, straight from the heading
        # vector: no modulo), P_H; the target's again in V_t
        x32 = f32(x)
        y32 = f32(y)
        hx = f32(F[HX, s])
        hy = f32(F[HY, s])
        for v in range(nv_pad):  # vectorises
            dxv = vp_x32[v] - x32
            dyv = vp_y32[v] - y32
            dist[v] = np.sqrt(dxv * dxv + dyv * dyv)
            rel[v] = f32(atan2_bearing(np.float64(hy * dxv - hx * dyv), np.float64(hx * dxv + hy * dyv))) \
                * RAD2DEG_F32
        for v in range(nv):
            g = OBS_VP + VP_STRIDE * v
            o[g + VP_DIST] = dist[v]
            o[g + VP_BEARING] = rel[v]
            o[g + VP_P_HAZARD] = vp_ph[b, v]
        tgt = I[TARGET, s]
        o[OBS_DEST_BEARING] = rel[tgt]
        o[OBS_DEST_DIST] = dist[tgt]
        o[OBS_DEST_P_HAZARD] = vp_ph[b, tgt]


_check_codes()

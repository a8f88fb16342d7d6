"""Configuration dataclasses for the core, one per component, defaults as docs/model.md lists them.

Every number of the world model and of the reward is here; a task (``tasks.py``) is a set of overrides.
Configs are frozen; derive variants with :func:`dataclasses.replace` or :func:`with_overrides`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from protocol.vocabulary import TURN_DEG

from .errors import ConfigError


@dataclass(frozen=True)
class TrafficConfig:
    """The UAMToolKit-like traffic generator."""

    fleet_size: int = 100
    """Aircraft in the fleet; also the most that can be airborne at once."""
    turnaround_s: float = 60.0
    """Ground time between two legs of one aircraft [s]."""
    window_h: float = 3.0
    """Length of an episode, a window of one traffic day [h]."""
    window_start_h: float = 7.0
    """Local time of day at which the window opens [h]; drives the population time-of-day factor."""
    first_departure_spread_s: float = 600.0
    """First legs depart uniformly within this long after the window opens [s]."""
    initial_speed_kn: tuple[float, float] | None = (5.0, 65.0)
    """Initial TAS range [kn]; ``None`` = start at cruise speed (T1–T2)."""
    cruise_fraction: tuple[float, float] = (0.5, 0.9)
    """Cruise TAS as a fraction of the type's maximum speed, drawn uniformly per flight."""
    gravity_distance_km: float = 15.0
    """Distance decay of the gravity demand model: weight ∝ catchment · exp(−d / this) [km]."""


@dataclass(frozen=True)
class EnergyConfig:
    """Linear battery model: E drops by base power × life-cycle factor every second."""

    initial_kwh: tuple[float, float] = (20.0, 250.0)
    """Initial energy per flight, uniform [kWh]."""
    base_power_kw: float = 366.0
    """Constant consumption at life-cycle factor 1 [kW]; 250 kWh lasts 41 min."""


@dataclass(frozen=True)
class HazardConfig:
    """Loss-of-control fields and no-fly zones (docs/model.md#9-hazards)."""

    sigma_m: float = 269.023
    """Spread of the field P_H = exp(−d²/2σ²) [m]."""
    loc_beta_std: float = 0.07238
    """Standard deviation of the half-normal draw β compared with P_H (0.26903²)."""
    radius_m: float = 1000.0
    """Within this distance of a centre the hazard draw and the δT_H penalty apply [m]."""
    nofly_beta: float = 0.2
    """P_H above which an aircraft violates a no-fly zone (≈483 m from the centre)."""
    loss_of_control: int = 0
    """How many loss-of-control fields to place at reset."""
    nofly: int = 0
    """How many no-fly zones to place at reset."""
    placement: str = "random_node"
    """``random_node`` (training: a random corridor-network node) or ``busiest`` (evaluation: the node
    the most nominal traffic flies over among those with no vertiport within ``placement_reach_m``, held
    static; docs/model.md, "Evaluation hazard placement")."""
    placement_margin_m: float = 500.0
    """Clearance beyond ``radius_m`` that the ``busiest`` placement keeps from every vertiport [m]. 500 m equals
    the landing distance d_goal, so no vertiport's landing disc touches the field's reach, and it covers the
    worst turn-away at spawn: heading straight at the centre at the top initial speed (65 kn) and the widest
    turn (6 °/s, radius ≈ 320 m) the closest approach stays beyond 1,000 m when the spawn point is
    ≥ √(1000² + 2·1000·320) ≈ 1,280 m from the centre, plus one 5 s decision step flown before the turn
    (≈ 190 m while accelerating): ≈ 1,470 m < 1,500 m."""
    max_hazards: int = 8
    """Capacity of the hazard arrays per episode."""

    @property
    def placement_reach_m(self) -> float:
        """No vertiport may lie this close to the ``busiest`` evaluation field's centre [m]: radius + margin."""
        return self.radius_m + self.placement_margin_m


@dataclass(frozen=True)
class WindConfig:
    """Uniform per-episode wind (T4+)."""

    enabled: bool = False
    speed_kn: tuple[float, float] = (0.0, 10.0)
    """Wind speed range [kn]."""
    direction_deg: tuple[float, float] = (0.0, 360.0)
    """Direction the wind blows FROM, range [deg]."""


@dataclass(frozen=True)
class BatteryConfig:
    """Battery life cycle and failure (the battery plugin)."""

    life_cycle_factor: tuple[float, float] = (1.0, 1.6)
    """Consumption multiplier of an aged battery, uniform per flight."""
    failure_probability: float = 0.0
    """Probability that a flight's battery fails (energy drops to zero) at a uniform time in its endurance."""


@dataclass(frozen=True)
class GroundRiskConfig:
    """Ground risk from population (the ground_risk plugin)."""

    raster: str = "auto"
    """Which population: ``auto`` (the scenario folder's population.tif/.tiff/.npz, else the synthetic NYC
    raster), ``synthetic_nyc``, a path to a user raster (.npz or GeoTIFF), or ``zero`` (nobody on the ground,
    only when asked for: ``--zero-population``). A population that leaves a vertiport uncovered is refused
    (docs/ground_risk.md)."""
    casualty_area_m2: float = 57.76
    """Area on the ground in which a falling vehicle causes a casualty [m²]: the RCC 321 area of a 7 m × 7 m
    vehicle and a standing person, as ``plugins.ballistic.BallisticConfig`` derives it (docs/ground_risk.md)."""


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward (docs/model.md#11-reward) and which terms are on."""

    energy_depleted: float = -2.0
    energy_low: float = -0.0015
    energy_low_kwh: float = 90.0
    hazard_triggered: float = -0.24
    hazard_near: float = -0.12
    vertiport_destination: float = 1.0
    vertiport_alternate: float = 0.5
    vertiport_departure: float = 0.5
    return_home_energy_scale_kwh: float = 1000.0
    population_b: float = 0.001
    step: float = -0.0001
    d_max_m: float = 647_391.47
    action_penalty: float = -0.001
    delta_p_max: float = -0.00015
    """Per-step population term δp_max·P_c; listed by the paper, used only when ``use_population_step``."""
    hazard_free_eps: float = 1e-3
    """A straight path 'carries no hazard' when its accumulated P_H stays below this."""
    use_energy: bool = True
    use_hazard: bool = True
    use_vertiport: bool = True
    use_population: bool = True
    use_population_step: bool = False
    use_step: bool = True
    use_action: bool = True


@dataclass(frozen=True)
class SimConfig:
    """Everything the core needs besides the scenario and the seed."""

    task: str = "T3"
    scenario: str = "nyc"
    dt_s: float = 1.0
    """Physics step [s]."""
    decision_dt_s: float = 5.0
    """Decision interval [s]; must be a whole number of physics steps."""
    d_goal_m: float = 500.0
    """Reaching a vertiport = within this distance of it [m]."""
    r_field_m: float = 500.0
    """Radius of the ring of hazard probes around ownship [m]."""
    capture_margin: float = 0.8
    """On its final leg a route-following aircraft flies no faster than this fraction of the speed at which its
    turn circle still passes through the vertiport (v = ω·d / (2·|sin β|), d the distance, β the bearing error),
    so that it can never orbit its destination with a turn radius larger than d_goal."""
    turn_deg: tuple[float, ...] = TURN_DEG
    """Heading change per decision step [deg] of the turning actions 0..4 (the paper's −5°, −1°, 0°, +1°, +5°:
    at most 1 °/s). Another set is an ablation of the MDP (docs/model.md#5-actions), never the benchmark's
    default; a DRL checkpoint records the set it trained with and is flown only with that set."""
    max_route_len: int = 64
    """Capacity of a route (waypoints) per aircraft."""
    record_tracks: bool = True
    """Keep each flight's lat/lon track at every decision step (for metrics and exports)."""
    plugins: tuple[str, ...] = ("battery", "wind", "loss_of_control", "nofly")
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    energy: EnergyConfig = field(default_factory=EnergyConfig)
    hazards: HazardConfig = field(default_factory=HazardConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    ground_risk: GroundRiskConfig = field(default_factory=GroundRiskConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        ratio = self.decision_dt_s / self.dt_s
        if self.dt_s <= 0 or ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"decision_dt_s ({self.decision_dt_s}) must be a positive multiple of dt_s ({self.dt_s})")
        lo, hi = self.energy.initial_kwh
        if not (0 < lo <= hi):
            raise ConfigError(f"energy range must satisfy 0 < lo <= hi, got {lo}-{hi} kWh")
        if self.traffic.fleet_size < 1:
            raise ConfigError(f"fleet_size must be >= 1, got {self.traffic.fleet_size}")
        if not self.hazards.placement_margin_m >= 0:
            raise ConfigError(f"hazards.placement_margin_m must be >= 0 m, got {self.hazards.placement_margin_m}")
        t = self.turn_deg
        if len(t) != len(TURN_DEG) or not all(isinstance(d, (int, float)) and math.isfinite(d) and abs(d) <= 180
                                              for d in t):
            raise ConfigError(f"turn_deg must be {len(TURN_DEG)} finite heading changes in [-180, 180] deg "
                              f"(one per turning action), got {t!r}")
        object.__setattr__(self, "turn_deg", tuple(float(d) for d in t))  # a list (JSON, a run file) too
        h = self.hazards
        if h.loss_of_control + h.nofly > h.max_hazards:
            raise ConfigError(f"{h.loss_of_control} loss-of-control fields + {h.nofly} no-fly zones at reset: "
                              f"more than the {h.max_hazards} hazards an episode holds (hazards.max_hazards)")

    @property
    def substeps(self) -> int:
        return int(round(self.decision_dt_s / self.dt_s))

    @property
    def decision_steps(self) -> int:
        """Decision steps in one episode window."""
        return int(round(self.traffic.window_h * 3600.0 / self.decision_dt_s))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SimConfig:
        """Inverse of :meth:`to_dict` (e.g. from a recording's metadata); unknown keys are refused."""
        subs = {f.name: f.type for f in dataclasses.fields(SimConfig)}
        kinds = {"traffic": TrafficConfig, "energy": EnergyConfig, "hazards": HazardConfig, "wind": WindConfig,
                 "battery": BatteryConfig, "ground_risk": GroundRiskConfig, "reward": RewardConfig}
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k not in subs:
                raise ConfigError(f"unknown config key {k!r}")
            if k in kinds:
                kw[k] = _build(kinds[k], v, k)
            elif k in ("plugins", "turn_deg"):
                kw[k] = tuple(v)
            else:
                kw[k] = v
        return SimConfig(**kw)


def _build(cls: type, values: dict[str, Any], where: str) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    bad = set(values) - names
    if bad:
        raise ConfigError(f"unknown key(s) in {where}: {sorted(bad)}")
    fixed = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return cls(**fixed)


def with_overrides(cfg: SimConfig, **overrides: Any) -> SimConfig:
    """Return ``cfg`` with dotted overrides, e.g. ``with_overrides(cfg, **{"energy.initial_kwh": (20, 90)})``."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        if "." in key:
            sect, name = key.split(".", 1)
            nested.setdefault(sect, {})[name] = value
        else:
            top[key] = value
    for sect, vals in nested.items():
        if not hasattr(cfg, sect):
            raise ConfigError(f"unknown config section {sect!r}")
        try:
            top[sect] = dataclasses.replace(getattr(cfg, sect), **vals)
        except TypeError as e:
            raise ConfigError(f"bad override in {sect}: {e}") from None
    try:
        return dataclasses.replace(cfg, **top)
    except TypeError as e:
        raise ConfigError(f"bad override: {e}") from None

"""Print the sanity-anchor table of docs/ground_risk.md: our P_c beside the critical-area casualty expectation
(RCC 321 / the density x area form behind JARUS SORA), the Dalamagkidis et al. (2008) fatality-given-exposure
with sheltering, and the SORA 2.5 intrinsic ground risk class, for the same bins of the synthetic raster.

    python tools/ground_risk_anchor.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# SORA 2.5 Table 2, the column of a UA up to 20 m and 120 m/s (ours: 7 m, up to 89.5 m/s): iGRC by the upper
# bound of the population density band [people/km²]; above 50,000 the operation is outside SORA
SORA25_20M_120MPS = ((5.0, 5), (50.0, 6), (500.0, 7), (5000.0, 8), (50000.0, 9))
ALPHA_J, BETA_J = 1e6, 100.0  # Dalamagkidis et al. (2008): 50 % fatality at 1 MJ for p_s = 0.5; 100 J threshold


def sora_igrc(density_km2: float) -> str:
    for bound, grc in SORA25_20M_120MPS:
        if density_km2 < bound:
            return str(grc)
    return "outside SORA (> 50,000 /km²)"


def p_fatality(energy_j: float, p_s: float) -> float:
    """Dalamagkidis et al. (2008): P(fatality | exposure) = 1 / (1 + sqrt(α/β) (β/E)^(1/(4 p_s)))."""
    return 1.0 / (1.0 + math.sqrt(ALPHA_J / BETA_J) * (BETA_J / energy_j) ** (1.0 / (4.0 * p_s)))


def main() -> int:
    from plugins.ballistic import BallisticConfig, _rk4, casualty_probability
    from plugins.population import cached_synthetic_nyc
    from sim_server.core.scenario import load_scenario

    cfg = BallisticConfig()
    a_c = cfg.casualty_area_m2
    # impact speed of a fall from 1,000 ft at 67 m/s (130 kn), the lowest lane
    x = d = vz = 0.0
    vx = 67.0
    while d < 304.8:
        x, d, vx, vz = _rk4(x, d, vx, vz, cfg.drag_k, cfg.g, 1e-3)
    energy = 0.5 * cfg.mass_kg * (vx * vx + vz * vz)
    sc = load_scenario("nyc")
    proj = sc.projection
    raster = cached_synthetic_nyc(proj.lat0, proj.lon0)
    bins = (("East River at ER03", "node", "ER03", 8.5),
            ("central Staten Island, night", "ll", (40.5795, -74.1502), 3.0),
            ("Upper West Side, 08:30", "ll", (40.7870, -73.9754), 8.5),
            ("Central Park, 13:00", "ll", (40.7812, -73.9665), 13.0),
            ("Midtown, 13:00", "ll", (40.7549, -73.9840), 13.0))
    print(f"impact energy (1,000 ft, 67 m/s): {energy / 1e6:.1f} MJ; A_c = {a_c:.2f} m²")
    print("| bin | people per ha | density [/km²] | our P_c (≥ 1 casualty) | A_c·ρ (expected people hit) "
          "| × P(fatal), p_s 0.25 / 0.5 / 0.75 | SORA 2.5 iGRC |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for name, kind, where, hour in bins:
        if kind == "node":
            px, py = sc.node_xy[sc.node_index[where]]
        else:
            px, py = proj.to_xy(*where)
        n = float(raster.people(float(px), float(py), hour))
        p_c = float(casualty_probability(n, a_c, raster.bin_area_m2)[0])
        e = a_c * n / raster.bin_area_m2
        fat = " / ".join(f"{e * p_fatality(energy, s):.2f}" for s in (0.25, 0.5, 0.75))
        print(f"| {name} | {n:,.0f} | {100 * n:,.0f} | {p_c:.3f} | {e:.2f} | {fat} | {sora_igrc(100 * n)} |")
    print("P(fatal | exposure) at that energy, p_s 0.25 / 0.5 / 0.75: "
          + " / ".join(f"{p_fatality(energy, s):.2f}" for s in (0.25, 0.5, 0.75)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

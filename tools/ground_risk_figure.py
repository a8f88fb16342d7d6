"""Draw docs/figures/ground_risk_population.png: the land mask and the synthetic NYC population, before (plain
Gaussians) and after (land only), with a zoom on the East River and the evaluation's loss-of-control nodes.

    python tools/ground_risk_figure.py [--out docs/figures/ground_risk_population.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from plugins.population import SYNTHETIC_EXTENT_M, nyc_land_mask, synthetic_nyc_raster
    from sim_server.core.scenario import load_scenario

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "figures" / "ground_risk_population.png"))
    p.add_argument("--hour", type=float, default=8.5, help="time of day of the population [h] (default 8.5)")
    args = p.parse_args(argv)

    sc = load_scenario("nyc")
    proj = sc.projection
    plain = synthetic_nyc_raster(proj, extent_m=SYNTHETIC_EXTENT_M, land_only=False)
    land = synthetic_nyc_raster(proj, extent_m=SYNTHETIC_EXTENT_M)
    n = land.shape[0]
    frac = nyc_land_mask().fraction(proj, land.x0, land.y0, land.cell_m, n, n)
    ext_km = np.array(land.extent) / 1000.0
    nodes = {k: sc.node_xy[sc.node_index[k]] / 1000.0 for k in ("ER03", "ER04")}
    vp = np.asarray(sc.vertiport_xy) / 1000.0

    fig, axes = plt.subplots(2, 3, figsize=(17, 11.5))
    zoom = (nodes["ER03"][0] - 4.0, nodes["ER03"][0] + 4.0, nodes["ER03"][1] - 3.0, nodes["ER03"][1] + 5.0)
    norm = LogNorm(vmin=1.0, vmax=3000.0)
    panels = ((frac, "land fraction of each 100 m bin (shipped mask)", "Greens", None),
              (plain.grid(args.hour), f"before: plain Gaussians, people per bin at {args.hour:g} h", "magma", norm),
              (land.grid(args.hour), f"after: land only, people per bin at {args.hour:g} h", "magma", norm))
    for col, (grid, title, cmap, nrm) in enumerate(panels):
        for row, box in enumerate((tuple(ext_km), zoom)):
            ax = axes[row][col]
            data = np.ma.masked_less(grid, 0.5) if nrm is not None else grid
            im = ax.imshow(data, origin="lower", extent=tuple(ext_km), cmap=cmap, norm=nrm,
                           vmin=None if nrm else 0.0, vmax=None if nrm else 1.0, interpolation="nearest")
            ax.scatter(vp[:, 0], vp[:, 1], s=10 if row == 0 else 30, c="#20c0ff", edgecolors="k", lw=0.3,
                       zorder=3)
            if row == 1:
                for name, (x, y) in nodes.items():
                    ax.plot(x, y, "+", color="#00e0ff", ms=14, mew=2, zorder=4)
                    ax.annotate(name, (x, y), xytext=(6, 6), textcoords="offset points", color="#00e0ff",
                                fontsize=10, weight="bold")
            ax.set_xlim(box[0], box[1])
            ax.set_ylim(box[2], box[3])
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            ax.set_xlabel("east [km]", fontsize=8)
            ax.set_ylabel("north [km]", fontsize=8)
            ax.set_title(title if row == 0 else "zoom: Lower Manhattan, the East River, Brooklyn", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    fig.suptitle("Synthetic NYC population over the land/water mask (vertiports: blue dots)", fontsize=12)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

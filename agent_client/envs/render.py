"""``render_mode`` of the envs: the viewer's picture (docs/view.md) drawn with matplotlib into an RGB array.

All three envs (single-aircraft, multi-aircraft, vector) hold one :class:`TrafficView`, which they tell
about every new frame (:meth:`TrafficView.observe`: trails, and the flights that ended, at their last
position) and ask for a picture in :meth:`TrafficView.render`. What is drawn under the traffic is the
viewer's :class:`sim_server.view.scene.Scene` (vertiports with their ids, corridors, hazard fields with
their reach, the population raster when ground risk is on), in the viewer's colours; aircraft are
triangles along their heading with a short trail, coloured by who flies them (``color_by="host"``: the
ownship apart from the background traffic in the single-aircraft env), by energy left (``"energy"``) or
by P_c (``"pc"``); ended flights are marked in the colour of their terminal state for 15 minutes.

Speed: the static layers are drawn once per episode into the Agg canvas and restored from a copy
(``copy_from_bbox`` / ``restore_region``); each picture then draws three collections and a text, about
10-20 ms at 640 x 640 px for 100 aircraft. Aircraft positions are the core's local plane (metres from the
scenario centre); the scene's geodetic layers go through the viewer's display plane
(:func:`sim_server.view.scene.plane`), which agrees with it to well under a pixel.

``"human"`` opens a matplotlib window (it needs a display: ``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux) and
updates it at every step; without a display the env refuses ``render_mode="human"`` with an
:class:`~agent_client.envs.errors.EnvError`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from sim_server.core.features import INDEX
from sim_server.core.terminal import TERMINAL_STATES

from .errors import EnvError

RENDER_FPS = 10
"""``metadata["render_fps"]`` of the envs (one picture per decision step; 10 pictures a second for a video)."""

COLOR_BY = ("host", "energy", "pc")
TRAIL = 12
"""Positions kept per aircraft for its trail (one per decision step: 1 minute)."""
END_KEEP_S = 900.0
"""How long an ended flight stays marked [sim s]."""
_HAZARD_ENDS = {"loss_of_control", "no_fly", "out_of_energy"}
_I_HEADING, _I_ENERGY, _I_PC = INDEX["heading"], INDEX["energy"], INDEX["p_casualty"]


def display_available() -> bool:
    """True where a matplotlib window can open (macOS, Windows, or an X11 / Wayland display on Linux)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


RENDER_MODES: list[str] = ["rgb_array", "human"] if display_available() else ["rgb_array"]
"""``metadata["render_modes"]``: ``human`` only where a display exists (so that Gymnasium's checker, which
makes the env once per declared mode, passes on a headless machine)."""


def check_render_mode(mode: str | None) -> str | None:
    """``mode`` if the envs can render it here, else :class:`EnvError` saying why."""
    if mode is None:
        return None
    if mode == "human" and not display_available():
        raise EnvError("render_mode 'human' needs a display (no DISPLAY or WAYLAND_DISPLAY is set); use "
                       "render_mode='rgb_array' and show or save the arrays yourself, or watch a running sim with "
                       "`aamcm view`")
    if mode not in ("rgb_array", "human"):
        raise EnvError(f"render_mode {mode!r} is not supported; use 'rgb_array' (or 'human' with a display)")
    return mode


def _rgb(hex_colour: str) -> tuple[float, float, float]:
    h = hex_colour.lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255)


def energy_rgb(e: np.ndarray, low: float = 90.0, full: float = 250.0) -> np.ndarray:
    """Red (empty) -> yellow (``low``) -> green (``full``), the viewer's energy colouring; (n, 3)."""
    red, yellow, green = np.array([214, 39, 40]) / 255, np.array([230, 190, 20]) / 255, np.array([44, 160, 44]) / 255
    e = np.asarray(e, dtype=float)
    u1 = np.clip(e / low, 0, 1)[:, None]
    u2 = np.clip((e - low) / (full - low), 0, 1)[:, None]
    return np.where(e[:, None] <= low, red + (yellow - red) * u1, yellow + (green - yellow) * u2)


def pc_rgb(p: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Blue (P_c <= 1e-6) -> red (P_c >= 1e-2), logarithmic; (n, 3)."""
    blue, red = np.array([70, 110, 200]) / 255, np.array([214, 39, 40]) / 255
    p = np.asarray(p, dtype=float)
    u = np.clip(np.log10(np.maximum(p, floor) / floor) / 4.0, 0, 1)[:, None]
    return blue + (red - blue) * u


class TrafficView:
    """The picture of one env's traffic (see the module doc). ``size``: (width, height) [px]."""

    def __init__(self, backend: Any, mode: str, *, size: tuple[int, int] = (640, 640), color_by: str = "host",
                 episode: int = 0) -> None:
        if color_by not in COLOR_BY:
            raise EnvError(f"color_by must be one of {', '.join(COLOR_BY)}, not {color_by!r}")
        self.backend = backend
        self.mode = mode
        self.size = (int(size[0]), int(size[1]))
        self.color_by = color_by
        self.episode = int(episode)
        self._seed: int | None = None
        self._days: list[int] = []
        self._scene = None
        self._scene_key: Any = None
        self._fig = None
        self._bg = None
        self._trails: dict[str, list[tuple[float, float]]] = {}
        self._ends: list[tuple[float, float, str, float]] = []  # x, y, state, t
        self._prev: tuple[list[str], np.ndarray] | None = None  # last frame's flights and xy (its rows)
        self._now: dict[str, Any] | None = None
        self._window = None
        self._palette: dict[str, tuple[float, float, float]] = {}

    # ------------------------------------------------------------------------------------------ inputs
    def reset(self, seed: int, days: int | Sequence[int]) -> None:
        """A new episode (or batch of episodes): forget trails and ends; the scene is rebuilt."""
        self._seed = int(seed)
        self._days = [int(days)] if isinstance(days, int | np.integer) else [int(d) for d in days]
        self._scene = None
        self._scene_key = None
        self._trails.clear()
        self._ends.clear()
        self._prev = None
        self._now = None
        self._palette.clear()

    def observe(self, frame: Any, owners: Sequence[str] | None = None) -> None:
        """Take the env's new frame (an ``agent_client.envs.backend.Frame``); ``owners``: a label per live row
        (who flies it) for the host colouring."""
        live = frame.live
        out = frame.outcome
        if out is not None and self._prev is not None and len(out.terminal) == len(self._prev[0]):
            ended = np.flatnonzero(out.terminal >= 0)
            for i in ended.tolist():
                x, y = self._prev[1][i]
                self._ends.append((float(x), float(y), TERMINAL_STATES[int(out.terminal[i])], float(live.t)))
        rows = np.flatnonzero(np.asarray(frame.episode) == self.episode) if len(live.flights) else np.zeros(0, int)
        xy = np.asarray(live.xy, dtype=float)
        flights = [live.flights[i] for i in rows.tolist()]
        seen = set(flights)
        for f, (x, y) in zip(flights, xy[rows].tolist(), strict=True):
            tr = self._trails.setdefault(f, [])
            tr.append((x, y))
            del tr[:-TRAIL]
        for f in [f for f in self._trails if f not in seen]:
            del self._trails[f]
        self._ends = [e for e in self._ends if live.t - e[3] <= END_KEEP_S]
        self._prev = (list(live.flights), xy)
        obs = np.asarray(live.obs)
        self._now = {"t": float(live.t), "step": int(live.step), "flights": flights, "xy": xy[rows],
                     "heading": obs[rows, _I_HEADING] if len(rows) else np.zeros(0),
                     "energy": obs[rows, _I_ENERGY] if len(rows) else np.zeros(0),
                     "pc": obs[rows, _I_PC] if len(rows) else np.zeros(0),
                     "owners": [owners[i] for i in rows.tolist()] if owners is not None else None}

    # ------------------------------------------------------------------------------------------ scene
    def _current_scene(self):
        from sim_server.view.scene import SceneBuilder, population_hour, scene_from_sim

        b = self.backend
        sim = getattr(b, "sim", None)
        t = self._now["t"] if self._now else 0.0
        if sim is not None and self.episode < sim.n_episodes:
            quarter = round(population_hour(sim, t) * 4) / 4
            key = (id(sim), sim.episodes[self.episode], sim.hazards.version, quarter)
            if key != self._scene_key:
                self._scene = scene_from_sim(sim, self.episode, t=t)
                self._scene_key = key
            return self._scene
        if self._seed is None:
            return None
        day = self._days[self.episode] if self.episode < len(self._days) else 0
        if self._scene_key is None or self._scene_key[0] != ("config", self._seed, day):
            self._builder = SceneBuilder(b.config, self._seed, day, scenario=b.scenario)
        pk = self._builder.population_key(t)
        key = (("config", self._seed, day), pk)
        if key != self._scene_key:
            self._scene = self._builder.scene(t)
            self._scene_key = key
        return self._scene

    # ------------------------------------------------------------------------------------------ drawing
    def _setup(self, scene) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle, Polygon

        from sim_server.view.scene import HAZARD_COLOURS, plane

        w, h = self.size
        dpi = 100
        fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor="#eef2f5")
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_axis_off()
        ax.set_facecolor("#eef2f5")
        c = scene.center
        b = scene.bounds
        x0, y0 = plane(b[0], b[1], c)
        x1, y1 = plane(b[2], b[3], c)
        cx, cy, span_x, span_y = (x0 + x1) / 2, (y0 + y1) / 2, float(x1 - x0), float(y1 - y0)
        k = min(w / span_x, h / span_y)  # px per metre, the same both ways
        ax.set_xlim(cx - w / k / 2, cx + w / k / 2)
        ax.set_ylim(cy - h / k / 2, cy + h / k / 2)
        ax.set_aspect("equal", adjustable="datalim")
        if scene.population is not None:
            p = scene.population
            px0, py0 = plane(p.bounds[0], p.bounds[1], c)
            px1, py1 = plane(p.bounds[2], p.bounds[3], c)
            ax.imshow(p.rgba, extent=(float(px0), float(px1), float(py0), float(py1)), origin="upper",
                      interpolation="nearest", zorder=0)
        e = scene.corridors
        if len(e):
            ax1, ay1 = plane(e[:, 0], e[:, 1], c)
            ax2, ay2 = plane(e[:, 2], e[:, 3], c)
            segs = np.stack([np.stack([ax1, ay1], 1), np.stack([ax2, ay2], 1)], axis=1)
            ax.add_collection(LineCollection(segs, colors="#9aa4ad", linewidths=0.8, zorder=1))
        for poly in scene.polygons:
            px, py = plane(poly[:, 0], poly[:, 1], c)
            ax.add_patch(Polygon(np.stack([px, py], 1), closed=True, facecolor=(0.58, 0.40, 0.74, 0.25),
                                 edgecolor="#9467bd", zorder=2))
        vl = np.array([[v["lat"], v["lon"]] for v in scene.vertiports]).reshape(-1, 2)
        vx, vy = plane(vl[:, 0], vl[:, 1], c)
        ax.scatter(vx, vy, marker="^", s=22, c="#222222", edgecolors="white", linewidths=0.5, zorder=5)
        for v, xv, yv in zip(scene.vertiports, vx.tolist(), vy.tolist(), strict=True):
            ax.annotate(v["id"], (xv, yv), xytext=(4, 2), textcoords="offset points", fontsize=5.5, color="#222",
                        zorder=5)
        self._hazard_artists = []
        for hz in scene.hazards:
            hx, hy = plane(hz["lat"], hz["lon"], c)
            col = HAZARD_COLOURS.get(hz["kind"], "#d62728")
            arts = [Circle((hx, hy), 2 * hz["sigma_m"], facecolor=col, alpha=0.2, edgecolor="none", zorder=3),
                    Circle((hx, hy), hz["sigma_m"], facecolor=col, alpha=0.35, edgecolor="none", zorder=3),
                    Circle((hx, hy), hz["reach_m"], facecolor="none", edgecolor=col, lw=1.2, zorder=3)]
            if abs(hz["radius_m"] - hz["reach_m"]) > 1:
                arts.append(Circle((hx, hy), hz["radius_m"], facecolor="none", edgecolor=col, lw=0.8, ls="--",
                                   zorder=3))
            for a in arts:
                ax.add_patch(a)
            self._hazard_artists.append((hz, arts))
        self._trail_lines = LineCollection([], linewidths=1.0, alpha=0.55, zorder=6, animated=True)
        self._planes = PolyCollection([], edgecolors=(0, 0, 0, 0.6), linewidths=0.5, zorder=7, animated=True)
        self._end_ring = ax.scatter([], [], s=18, facecolors="none", linewidths=1.0, zorder=4, animated=True)
        self._end_x = ax.scatter([], [], s=18, marker="x", linewidths=1.0, zorder=4, animated=True)
        ax.add_collection(self._trail_lines)
        ax.add_collection(self._planes)
        self._text = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", ha="left", fontsize=8,
                             family="monospace", zorder=8, animated=True,
                             bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 2})
        self._moving = any(hz["vx"] or hz["vy"] for hz in scene.hazards)
        canvas.draw()
        self._bg = canvas.copy_from_bbox(fig.bbox)
        self._fig, self._canvas, self._ax, self._k = fig, canvas, ax, k
        self._drawn_scene = scene

    def draw(self) -> np.ndarray:
        """The current picture, (height, width, 3) uint8."""
        from sim_server.view.scene import HOST_COLOURS, TERMINAL_COLOURS, UNOWNED_COLOUR, plane

        scene = self._current_scene()
        w, h = self.size
        if scene is None:  # before the first reset
            return np.full((h, w, 3), 238, dtype=np.uint8)
        if self._fig is None or self._drawn_scene is not scene:
            self._setup(scene)
        canvas, ax, k = self._canvas, self._ax, self._k
        canvas.restore_region(self._bg)
        now = self._now or {"t": 0.0, "step": 0, "flights": [], "xy": np.zeros((0, 2)), "heading": np.zeros(0),
                            "energy": np.zeros(0), "pc": np.zeros(0), "owners": None}
        n = len(now["flights"])
        if self._moving:  # moving hazards: their patches follow the clock (drawn over the background copy)
            for hz, arts in self._hazard_artists:
                h2 = scene.hazards_at(now["t"])[scene.hazards.index(hz)]
                hx, hy = plane(h2["lat"], h2["lon"], scene.center)
                for a in arts:
                    a.center = (float(hx), float(hy))
                    ax.draw_artist(a)
        # colours
        if self.color_by == "energy":
            rgb = energy_rgb(now["energy"], scene.low_energy_kwh)
        elif self.color_by == "pc":
            rgb = pc_rgb(now["pc"])
        else:
            owners = now["owners"] or ["env"] * n
            pal = self._palette  # kept for the episode: a host keeps its colour
            for o in owners:
                if o not in pal:
                    pal[o] = _rgb(HOST_COLOURS[len(pal) % len(HOST_COLOURS)]) if o else _rgb(UNOWNED_COLOUR)
            rgb = np.array([pal[o] for o in owners]).reshape(-1, 3)
        # ends
        ends = self._ends
        for art, want in ((self._end_ring, False), (self._end_x, True)):
            sel = [e for e in ends if (e[2] in _HAZARD_ENDS) == want]
            art.set_offsets(np.array([[e[0], e[1]] for e in sel]).reshape(-1, 2))
            cols = [_rgb(TERMINAL_COLOURS.get(e[2], "#000000")) for e in sel]
            if want:
                art.set_color(cols if cols else "k")
            else:
                art.set_edgecolors(cols if cols else "k")
            ax.draw_artist(art)
        # trails and aircraft
        segs = [np.asarray(self._trails[f]) for f in now["flights"]]
        keep = [i for i, s in enumerate(segs) if len(s) >= 2]
        self._trail_lines.set_segments([segs[i] for i in keep])
        self._trail_lines.set_color(rgb[keep] if keep else "k")
        ax.draw_artist(self._trail_lines)
        if n:
            xy = now["xy"]
            a = np.radians(now["heading"])
            sa, ca = np.sin(a)[:, None], np.cos(a)[:, None]
            # triangle 11 px long, 7 px wide, nose along the heading (compass: x east = sin, y north = cos)
            fwd = np.hstack([sa, ca]) / k
            side = np.hstack([ca, -sa]) / k
            verts = np.stack([xy + 7 * fwd, xy - 4 * fwd + 3.5 * side, xy - 4 * fwd - 3.5 * side], axis=1)
            self._planes.set_verts(verts)
            self._planes.set_facecolor(rgb)
        else:
            self._planes.set_verts([])
        ax.draw_artist(self._planes)
        start = scene.window_start_h * 3600 + now["t"]
        hms = f"{int(start // 3600) % 24:02d}:{int(start % 3600 // 60):02d}:{int(start % 60):02d}"
        self._text.set_text(f"{hms}  step {now['step']}  {n} airborne")
        ax.draw_artist(self._text)
        buf = np.asarray(canvas.buffer_rgba())
        return buf[..., :3].copy()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the picture; ``human``: show it in a window (None)."""
        img = self.draw()
        if self.mode == "rgb_array":
            return img
        self._show(img)
        return None

    def _show(self, img: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._window is None or not plt.fignum_exists(self._window[0].number):
            plt.ion()
            fig = plt.figure("aamcm", figsize=(self.size[0] / 100, self.size[1] / 100))
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._window = (fig, ax.imshow(img))
        else:
            self._window[1].set_data(img)
        self._window[0].canvas.draw_idle()
        plt.pause(1.0 / RENDER_FPS / 10)

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
        self._fig = None
        self._bg = None


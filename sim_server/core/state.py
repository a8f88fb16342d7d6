"""Per-aircraft state as flat arrays over slots (episode-major), growing when aircraft are created.

A *slot* is one aircraft of one episode: slot ``s`` belongs to episode ``ep[s]``. The fleet of episode b
occupies slots ``b*N .. b*N+N-1``; aircraft created by the stack are appended at the end. Each slot flies
its aircraft's flights one after the other.

The fields are stored by dtype in four matrices, one row per field (``f`` float64, ``i`` int64, ``c`` int8,
``b`` bool; the layout is declared in :mod:`sim_server.core.kernel`, whose compiled loops index them), and
each field is also an attribute: a 1-D view of its row (``state.x is state.f[kernel.X]``). Write fields in
place (``state.x[s] = ...``); rebinding one (``state.x = ...``) would detach it from the matrix and is
refused.
"""

from __future__ import annotations

import numpy as np

from .kernel import BOOL_FIELDS, F64_FIELDS, I8_FIELDS, I64_FIELDS, MODE_HEADING, MODE_ROUTE

__all__ = ["FIELD_NAMES", "MODE_HEADING", "MODE_ROUTE", "SlotState"]

# (matrix attribute, dtype, fields) of the four groups
_GROUPS: tuple[tuple[str, type, tuple[tuple[str, object], ...]], ...] = (
    ("f", np.float64, F64_FIELDS),
    ("i", np.int64, I64_FIELDS),
    ("c", np.int8, I8_FIELDS),
    ("b", np.bool_, BOOL_FIELDS),
)
# (name, dtype, fill) of every per-slot field; routes are 2-D/3-D and handled apart.
_FIELDS: tuple[tuple[str, type, object], ...] = tuple(
    (name, dtype, fill) for _, dtype, fields in _GROUPS for name, fill in fields
)
FIELD_NAMES = frozenset(name for name, _, _ in _FIELDS)


class SlotState:
    """All per-slot arrays, as attributes. ``route_xy`` (S, W, 2) and ``route_rem`` (S, W) hold routes."""

    def __init__(self, n_slots: int, route_capacity: int) -> None:
        object.__setattr__(self, "n", 0)
        self.route_capacity = route_capacity
        for attr, dtype, fields in _GROUPS:
            object.__setattr__(self, attr, np.zeros((len(fields), 0), dtype=dtype))
        self.route_xy = np.zeros((0, route_capacity, 2))
        self.route_rem = np.zeros((0, route_capacity))
        self._views()
        self.grow(n_slots)

    def _views(self) -> None:
        for attr, _, fields in _GROUPS:
            m = getattr(self, attr)
            for row, (name, _) in enumerate(fields):
                object.__setattr__(self, name, m[row])

    def __setattr__(self, name: str, value) -> None:
        if name in FIELD_NAMES or name in ("f", "i", "c", "b"):
            raise AttributeError(f"SlotState.{name} is a view of the slot matrices: write it in place "
                                 f"(state.{name}[...] = value)")
        object.__setattr__(self, name, value)

    def grow(self, k: int) -> np.ndarray:
        """Append ``k`` empty slots; return their indices."""
        n = self.n
        for attr, dtype, fields in _GROUPS:
            old = getattr(self, attr)
            new = np.empty((len(fields), n + k), dtype=dtype)
            new[:, :n] = old
            new[:, n:] = np.array([fill for _, fill in fields], dtype=dtype)[:, None]
            object.__setattr__(self, attr, new)
        self.route_xy = np.concatenate([self.route_xy, np.zeros((k, self.route_capacity, 2))])
        self.route_rem = np.concatenate([self.route_rem, np.zeros((k, self.route_capacity))])
        object.__setattr__(self, "n", n + k)
        self._views()
        return np.arange(n, n + k)

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in FIELD_NAMES}

    def __setstate__(self, d: dict) -> None:
        for k, v in d.items():
            object.__setattr__(self, k, v)
        self._views()

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of every array (for determinism checks and verification)."""
        out = {name: getattr(self, name).copy() for name, _, _ in _FIELDS}
        out["route_xy"] = self.route_xy.copy()
        out["route_rem"] = self.route_rem.copy()
        return out

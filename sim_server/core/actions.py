"""The discrete action set (docs/model.md#5-actions) and the reroute command."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol import vocabulary  # the action names are wire vocabulary, declared there

ACTION_NAMES = vocabulary.ACTION_NAMES
N_ACTIONS = len(ACTION_NAMES)
NO_ACTION = ACTION_NAMES.index("no_action")
USE_ROUTE = ACTION_NAMES.index("use_route")
UNSET = -1  # no action received: treated as no_action


@dataclass(frozen=True)
class Reroute:
    """Fly to vertiport index ``vertiport`` through ``waypoints_xy`` (K, 2) [m, local ENU]."""

    vertiport: int
    waypoints_xy: np.ndarray

"""The discrete action set (docs/model.md#5-actions) and the reroute command."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACTION_NAMES = ("turn_left_5", "turn_left_1", "hold_heading", "turn_right_1", "turn_right_5", "no_action", "use_route")
N_ACTIONS = len(ACTION_NAMES)
TURN_DEG = np.array([-5.0, -1.0, 0.0, 1.0, 5.0])  # heading change per decision step of actions 0..4 [deg]
NO_ACTION = 5
USE_ROUTE = 6
UNSET = -1  # no action received: treated as no_action


@dataclass(frozen=True)
class Reroute:
    """Fly to vertiport index ``vertiport`` through ``waypoints_xy`` (K, 2) [m, local ENU]."""

    vertiport: int
    waypoints_xy: np.ndarray

"""Reward formulas the core computes outside its compiled kernel, for the rare rows that need them.

The terms and their weights: docs/model.md#11-reward; the ground-risk term: docs/ground_risk.md, "Penalty
(δT_population)".
"""

from __future__ import annotations

import math

import numpy as np


def population_penalty(p_c: np.ndarray | float, p_p: np.ndarray | float, b: float = 0.001) -> np.ndarray:
    """δT_population = -log(1 + x/b) / log(1 + 1/b), x = P_c * P_p clipped to [0, 1]; in [-1, 0]."""
    if not b > 0:
        raise ValueError(f"b must be positive, got {b}")
    x = np.clip(np.asarray(p_c, dtype=float) * np.asarray(p_p, dtype=float), 0.0, 1.0)
    return -np.log1p(x / b) / math.log1p(1.0 / b)

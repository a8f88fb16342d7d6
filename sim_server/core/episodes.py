"""What makes one episode (its seed and traffic day) and the independent random streams it draws from.

Each model that draws random numbers has its own stream, seeded from (seed, day, stream), so that switching
one model on never shifts another's draws. Plugins draw from these streams too (through
:mod:`sim_server.core.plugin_api`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STREAM_TRAFFIC, STREAM_HAZARD, STREAM_WIND, STREAM_BATTERY, STREAM_DRAWS = range(5)


@dataclass(frozen=True)
class EpisodeSpec:
    """What makes one episode: the run's seed and the traffic day."""

    seed: int = 0
    day: int = 0

    def rng(self, stream: int) -> np.random.Generator:
        """The generator of ``stream`` (one of the ``STREAM_*`` numbers) of this episode."""
        return np.random.default_rng(np.random.SeedSequence([int(self.seed), int(self.day), stream]))

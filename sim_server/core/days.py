"""Traffic-day streams: which days evaluation flies, which days training draws from, and how to tell them apart.

A traffic day is ``EpisodeSpec(seed, day)``: every random draw of that day (flights, initial energies, battery
failures, wind, the no-fly zone and, in training, the hazard nodes) is seeded by the pair. The paper trained on
40 generated days and evaluated on 100 others; here the three uses get disjoint ranges of ``day`` so that no
evaluation ever flies a day a policy was trained on (docs/training.md, "Held-out days"):

==============  ==========================  ==================================================================
stream          days                        used by
==============  ==========================  ==================================================================
evaluation      0 .. 999,999                ``aamcm eval`` (days 0..N-1), ``aamcm demo``, ``aamcm sim --day``
training        1,000,000 .. 1,999,999      ``aamcm train`` episodes (day 1,000,000 + i, i < ``--train-days``)
validation      2,000,000 .. 2,999,999      the evaluations inside ``aamcm train`` that pick ``best.pt``
==============  ==========================  ==================================================================

A checkpoint records the seed and the training and validation day ranges it used; ``aamcm eval`` refuses a
checkpoint whose training or validation days overlap the days it is asked to fly.
"""

from __future__ import annotations

from dataclasses import dataclass

STREAM_SIZE = 1_000_000  # days per stream
EVALUATION_START = 0
TRAINING_START = 1_000_000
VALIDATION_START = 2_000_000
MAX_DAY = 2**62  # days are int64 on the wire and in recordings


@dataclass(frozen=True)
class DayRange:
    """Days ``start .. stop-1`` of traffic seed ``seed``."""

    seed: int
    start: int
    stop: int

    def overlaps(self, other: DayRange) -> bool:
        return self.seed == other.seed and self.start < other.stop and other.start < self.stop

    def as_dict(self) -> dict[str, int]:
        return {"seed": int(self.seed), "start": int(self.start), "stop": int(self.stop)}

    @classmethod
    def from_dict(cls, d: dict) -> DayRange:
        return cls(int(d["seed"]), int(d["start"]), int(d["stop"]))

    def __str__(self) -> str:
        return f"days {self.start}..{self.stop - 1} of seed {self.seed}"


def stream_range(start: int, n: int, seed: int) -> DayRange:
    """The first ``n`` days of the stream that begins at ``start``; ValueError if ``n`` overflows the stream."""
    if not 1 <= n <= STREAM_SIZE:
        raise ValueError(f"a day stream holds 1..{STREAM_SIZE} days, asked for {n}")
    return DayRange(int(seed), int(start), int(start) + int(n))


def training_days(n: int, seed: int) -> DayRange:
    return stream_range(TRAINING_START, n, seed)


def validation_days(n: int, seed: int) -> DayRange:
    return stream_range(VALIDATION_START, n, seed)


def evaluation_days(n: int, seed: int, first: int = EVALUATION_START) -> DayRange:
    return DayRange(int(seed), int(first), int(first) + int(n))

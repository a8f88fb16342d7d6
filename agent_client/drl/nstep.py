"""n-step returns for the replay learner: one-step transitions of aircraft slots in, n-step transitions out.

SACD-A's critics learn from one 5-s decision at a time, and a flight's value is decided by its outcome tens of
steps later (docs/training.md, "SACD-A: n-step returns"). An n-step transition shortens that chain of
bootstraps by n (Sutton 1988; Rainbow, Hessel et al. 2018; R2D2, Kapturowski et al. 2019)::

    (s_t, a_t, R = Σ_{k<m} γ^k r_{t+k}, s_{t+m}, done, γ^m)      m = n, or fewer when the flight ends first

and the target becomes ``R + γ^m (1 − done) V(s_{t+m})``. As in Rainbow and R2D2 the intermediate actions are
not corrected for being off-policy, and the soft value's entropy bonus is counted only at ``s_{t+m}``.

Every slot keeps its last ``n − 1`` unfinished transitions (oldest first); a step adds one per flying slot,
emits the slot's oldest once it is n steps old, and, when the flight ends (a real terminal or the window's end),
emits all of the slot's pending ones with that final observation, so a return never spans two flights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .experience import StepBatch


@dataclass
class Transitions:
    """Replay rows: ``(obs, action, return, next_obs, done, discount of the bootstrap)``."""

    obs: np.ndarray  # (k, D) float32
    actions: np.ndarray  # (k,) int64
    returns: np.ndarray  # (k,) float32, Σ γ^i r over the m steps
    next_obs: np.ndarray  # (k, D) float32, the observation m steps later (0 when done)
    done: np.ndarray  # (k,) float32, 1 = a real terminal: no bootstrap
    discount: np.ndarray  # (k,) float32, γ^m


class NStepReturns:
    """Accumulates the one-step :class:`StepBatch` es of one :class:`FleetStepper` into n-step transitions."""

    def __init__(self, n: int, gamma: float, n_slots: int, obs_dim: int) -> None:
        if n < 1:
            raise ValueError(f"n_step must be >= 1, got {n}")
        self.n = n
        self.powers = float(gamma) ** np.arange(n + 1)  # γ^0 … γ^n, float64
        self.obs = np.zeros((n_slots, n, obs_dim), dtype=np.float32)
        self.actions = np.zeros((n_slots, n), dtype=np.int64)
        self.returns = np.zeros((n_slots, n), dtype=np.float64)
        self.count = np.zeros(n_slots, dtype=np.int64)  # pending transitions per slot; entry j is count − j steps old

    def push(self, sb: StepBatch) -> Transitions:
        """Add one decision step's transitions; return those that are complete."""
        s = sb.slots
        out: list[tuple[np.ndarray, ...]] = []
        if len(s):
            c = self.count[s]
            self.obs[s, c] = sb.obs
            self.actions[s, c] = sb.actions
            self.returns[s, c] = 0.0
            c = c + 1
            self.count[s] = c
            j = np.arange(self.n)
            live = j[None, :] < c[:, None]  # (k, n)
            age = np.where(live, c[:, None] - 1 - j[None, :], 0)  # steps already summed into entry j
            self.returns[s] += np.where(live, self.powers[age] * sb.reward[:, None].astype(np.float64), 0.0)
            ended = sb.ended
            done = sb.done.astype(np.float32)
            # flights that go on: the oldest entry is n steps old -> emit it and shift the rest
            full = ~ended & (c == self.n)
            if full.any():
                sf = s[full]
                out.append((self.obs[sf, 0], self.actions[sf, 0], self.returns[sf, 0], sb.next_obs[full],
                            np.zeros(len(sf), np.float32), np.full(len(sf), self.powers[self.n])))
                self.obs[sf, :-1] = self.obs[sf, 1:]
                self.actions[sf, :-1] = self.actions[sf, 1:]
                self.returns[sf, :-1] = self.returns[sf, 1:]
                self.count[sf] -= 1
            # flights that ended: every pending entry bootstraps (or not) from the final observation
            if ended.any():
                rows, js = np.nonzero(live & ended[:, None])
                se = s[rows]
                m = c[rows] - js  # steps each entry spans
                out.append((self.obs[se, js], self.actions[se, js], self.returns[se, js], sb.next_obs[rows],
                            done[rows], self.powers[m]))
                self.count[s[ended]] = 0
        if not out:
            d = self.obs.shape[2]
            empty_f = np.zeros(0, np.float32)
            return Transitions(np.zeros((0, d), np.float32), np.zeros(0, np.int64), empty_f,
                               np.zeros((0, d), np.float32), empty_f, empty_f)
        obs, act, ret, nxt, done_, disc = (np.concatenate(x) for x in zip(*out, strict=True))
        return Transitions(obs, act, ret.astype(np.float32), nxt, done_.astype(np.float32),
                           disc.astype(np.float32))

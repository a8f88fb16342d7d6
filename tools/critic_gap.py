"""Can SACD-A's critics rank its actions? The action gap against the critics' own disagreement.

SACD-A's actor follows its twin critics: π(a|s) ∝ exp(Q(s, a) / α). The greedy policy that evaluation flies
is the action the critics rate best, so it can only be as good as their *ranking* of the 7 actions. This tool
flies a SACD-A checkpoint greedily (as ``aamcm eval`` does) on validation days with the evaluation's static
field and, at every decision of every aircraft, reads both critics' Q(s, ·) (``--act critic`` flies the min
critic's argmax instead, to compare the two policies). It reports:

- the **action gap**: min-critic Q of the best action minus that of the second best;
- the **twin disagreement**: |Q1 − Q2| on the same state and action — two critics trained on the same
  batches from different initialisations; where they disagree by more than the gap, the ranking is noise;
- how often the two critics **pick the same best action**, and how often the actor's greedy choice is the
  min-critic's best;
- the critic's error against the flown flights: min-critic Q(s, a) minus the discounted return that
  followed (flights that ended in a terminal state; a soft Q-value also counts the entropy bonus of a
  stochastic policy, so against greedy flights it reads a little high).

    python tools/critic_gap.py agent_client/drl/policies/sacd-a.pt --task T5 --days 4

It prints a table (median and quartiles over decisions) and, with ``--json``, one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from select_policy import SELECTION_OFFSET, validation_window_error  # its neighbour in tools/ (on sys.path as a script)

from agent_client.drl.experience import FleetStepper, reached_fraction
from agent_client.drl.sacd import SACD
from agent_client.drl.train import load_checkpoint_file, make_algo_args
from sim_server.core.days import VALIDATION_START
from sim_server.core.scenario import load_scenario
from sim_server.episode import build_config, parse_energy


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = Σ_k γ^k r_{t+k} of one flight's per-decision rewards (in order), for every t."""
    out = np.empty(len(rewards), dtype=np.float64)
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = float(rewards[t]) + gamma * g
        out[t] = g
    return out


def learner_from_checkpoint(path: str | Path) -> SACD:
    """A SACD-A learner holding a checkpoint's actor and critics (no replay buffer is filled)."""
    ckpt = load_checkpoint_file(path)
    if ckpt.get("algo") != "sacd-a":
        raise SystemExit(f"{path}: a {ckpt.get('algo')!r} checkpoint; this tool reads SACD-A critics")
    learner = SACD(make_algo_args("sacd-a", {**ckpt["args"], "compile": False, "buffer_size": 1}), seed=0)
    learner.load_weights(ckpt["weights"])
    return learner


@torch.inference_mode()
def measure(learner: SACD, config: Any, *, days: list[int], seed: int = 0, scenario: Any = None,
            act: str = "actor") -> dict[str, Any]:
    """Fly ``days`` greedily (one batched simulation) and collect the statistics of the module docstring.
    ``act``: whose argmax flies — ``actor`` (what evaluation flies) or ``critic`` (the min critic's best)."""
    if act not in ("actor", "critic"):
        raise ValueError(f"act must be actor or critic, not {act!r}")
    stepper = FleetStepper(config, seed=seed, days=days, n_episodes=len(days), rng=np.random.default_rng(0),
                           scenario=scenario)
    q_rows, a_rows = [], []
    flight_rows: dict[int, list[int]] = {}
    flight_rewards: dict[int, list[float]] = {}
    returns: dict[int, float] = {}  # row -> discounted return that followed (flights ended by a terminal state)
    n = 0
    while stepper.episodes_done == 0:
        obs = torch.as_tensor(stepper.obs)
        if len(obs):
            q = learner.qf(obs)  # (2, n, |A|)
            greedy = learner.actor.logits(obs).argmax(1)
            flown = greedy if act == "actor" else q.min(0).values.argmax(1)
            q_rows.append(q.permute(1, 0, 2).numpy().astype(np.float64))
            a_rows.append(np.stack([greedy.numpy(), flown.numpy()], axis=1))
        sb = stepper.step(flown.numpy() if len(obs) else np.zeros(0, dtype=np.int64))
        for i, (slot, r, done, ended) in enumerate(zip(sb.slots.tolist(), sb.reward.tolist(), sb.done.tolist(),
                                                        sb.ended.tolist(), strict=True)):
            flight_rows.setdefault(slot, []).append(n + i)
            flight_rewards.setdefault(slot, []).append(r)
            if ended:
                rows, rew = flight_rows.pop(slot), flight_rewards.pop(slot)
                if done:  # a real terminal state: the return is complete
                    returns.update(zip(rows, discounted_returns(np.asarray(rew), learner.args.gamma), strict=True))
        n += len(sb.slots)
    _, terminals = stepper.drain_flights()
    q = np.concatenate(q_rows)  # (N, 2, |A|)
    greedy, acted = np.concatenate(a_rows).T  # the actor's argmax, the action flown
    q_min = q.min(axis=1)
    order = np.argsort(-q_min, axis=1)
    best, second = order[:, 0], order[:, 1]
    idx = np.arange(len(q))
    gap = q_min[idx, best] - q_min[idx, second]
    disagree = np.abs(q[:, 0, :] - q[:, 1, :])  # (N, |A|)
    twin_on_pair = np.maximum(disagree[idx, best], disagree[idx, second])
    rows = np.fromiter(returns.keys(), dtype=np.int64, count=len(returns))
    g = np.fromiter(returns.values(), dtype=np.float64, count=len(returns))
    err = q_min[rows, acted[rows]] - g

    def quart(x: np.ndarray) -> list[float]:
        return [float(v) for v in np.percentile(x, [25, 50, 75])] if len(x) else [float("nan")] * 3

    return {
        "decisions": int(len(q)),
        "decisions_with_return": int(len(rows)),
        "action_gap_q": quart(gap),
        "twin_disagreement_q": quart(disagree.mean(axis=1)),
        "gap_below_twin_disagreement": float(np.mean(gap < twin_on_pair)),
        "twins_pick_same_best": float(np.mean(q[:, 0, :].argmax(1) == q[:, 1, :].argmax(1))),
        "actor_greedy_is_critic_best": float(np.mean(greedy == best)),
        "value_q": quart(q_min[idx, acted]),
        "critic_minus_return": {"mean": float(err.mean()) if len(err) else float("nan"),
                                "rms": float(np.sqrt(np.mean(err ** 2))) if len(err) else float("nan")},
        "alpha": float(learner.alpha),
        "act": act,
        "flights": int(len(terminals)),
        "reached_vertiport": reached_fraction(terminals),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a SACD-A best.pt, or the shipped agent_client/drl/policies/sacd-a.pt")
    ap.add_argument("--task", default="T5")
    ap.add_argument("--energy", default="20-250")
    ap.add_argument("--days", type=int, default=4)
    ap.add_argument("--first", type=int, default=VALIDATION_START + SELECTION_OFFSET,
                    help="first validation day flown (default: %(default)s)")
    ap.add_argument("--act", choices=("actor", "critic"), default="actor",
                    help="fly the actor's argmax (what evaluation flies; default) or the min critic's")
    ap.add_argument("--json", action="store_true", help="print one JSON line instead of the table")
    a = ap.parse_args(argv)
    why = validation_window_error(a.first, a.days)
    if why:
        print(why, file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    learner = learner_from_checkpoint(a.checkpoint)
    config = build_config(a.task, energy=parse_energy(a.energy))
    out = measure(learner, config, days=list(range(a.first, a.first + a.days)), scenario=load_scenario("nyc"),
                  act=a.act)
    out.update(checkpoint=str(a.checkpoint), task=a.task.upper(), first_day=a.first, days=a.days)
    if a.json:
        print(json.dumps(out))
        return 0
    print(f"{a.checkpoint}: {out['decisions']:,} decisions flying the {a.act}'s argmax, {a.task.upper()}, {a.days} "
          f"validation days from {a.first}, α = {out['alpha']:.2e}; reached a vertiport: "
          f"{out['reached_vertiport']:.1%} of {out['flights']:,} flights")
    print("| quantity | 25 % | median | 75 % |\n|---|---|---|---|")
    for name, key in (("action gap (best − second, min critic)", "action_gap_q"),
                      ("twin disagreement |Q1 − Q2| (mean over actions)", "twin_disagreement_q"),
                      ("Q_min(s, a) of the flown action", "value_q")):
        lo, mid, hi = out[key]
        print(f"| {name} | {lo:.2e} | {mid:.2e} | {hi:.2e} |")
    print(f"gap below the twins' disagreement on those two actions: {out['gap_below_twin_disagreement']:.1%}; "
          f"the twins pick the same best action: {out['twins_pick_same_best']:.1%}; the actor's greedy action is "
          f"the min critic's best: {out['actor_greedy_is_critic_best']:.1%}")
    e = out["critic_minus_return"]
    print(f"critic − discounted return that followed ({out['decisions_with_return']:,} decisions of flights that "
          f"ended in a terminal state): mean {e['mean']:+.3f}, rms {e['rms']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

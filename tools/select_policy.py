"""Choose between trained checkpoints on validation days that no run selected on, never on evaluation days.

Each training run keeps the ``best.pt`` of its own short validation (the first ``--eval-days`` days of
the validation stream). To choose *between* runs without touching the held-out evaluation days, this
tool flies every candidate on a later stretch of the validation stream (default: 20 days from
2,000,100, which no run's ``--eval-days`` reaches) with the evaluation's static field, and prints the
reached-vertiport, loss-of-control, no-fly, out-of-energy and destination fractions with the paired
difference against the first candidate (the bootstrap over days of ``aamcm eval``, ``sim_server.summary``).

    python tools/select_policy.py --task T5 d2mav-a:runs/a/T5/best.pt d2mav-a:runs/b/T5/best.pt

It prints one JSON line per candidate and a last line naming the best one by reached-vertiport.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from agent_client.cli.eval import run_chunk
from sim_server.core.days import EVALUATION_START, STREAM_SIZE, VALIDATION_START
from sim_server.core.terminal import CODE, LOSS_OF_CONTROL, REACHED_VERTIPORT
from sim_server.episode import add_turns_option, parse_energy, parse_turns
from sim_server.summary import bootstrap_difference, bootstrap_interval

SELECTION_OFFSET = 100  # past any run's --eval-days, so no candidate was chosen on these days


def validation_window_error(first: int, days: int) -> str | None:
    """Why ``days`` days from ``first`` are not a stretch of the validation stream (None when they are)."""
    if days >= 1 and VALIDATION_START <= first and first + days <= VALIDATION_START + STREAM_SIZE:
        return None
    return (f"--first {first} --days {days}: flies validation days only "
            f"({VALIDATION_START}..{VALIDATION_START + STREAM_SIZE - 1}), never evaluation days ({EVALUATION_START}..)")


def columns(result: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-flight (day, reached a vertiport, loss of control) of one candidate's chunk."""
    term = result["terminal"]
    return result["day"], np.isin(term, REACHED_VERTIPORT), term == LOSS_OF_CONTROL


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("candidates", nargs="+", metavar="KIND:CHECKPOINT")
    ap.add_argument("--task", default="T5")
    ap.add_argument("--energy", default="20-250")
    ap.add_argument("--days", type=int, default=20)
    ap.add_argument("--first", type=int, default=VALIDATION_START + SELECTION_OFFSET,
                    help="first validation day flown (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    add_turns_option(ap, "; as aamcm eval --turns (a checkpoint trained with another set is refused)")
    a = ap.parse_args(argv)
    why = validation_window_error(a.first, a.days)
    if why:
        print(why, file=sys.stderr)
        return 2
    days = list(range(a.first, a.first + a.days))
    jobs = [{"index": i, "agent": c, "days": days, "seed": a.seed, "task": a.task, "scenario": "nyc",
             "energy": parse_energy(a.energy), "window_h": None,
             "turn_deg": parse_turns(a.turns)} for i, c in enumerate(a.candidates)]
    with ProcessPoolExecutor(a.workers, mp_context=get_context("spawn")) as pool:
        results = list(pool.map(run_chunk, jobs))
    cols = [columns(r) for r in results]
    first_day, first_reached, _ = cols[0]
    scores = []
    for c, r, (day, reached, loc) in zip(a.candidates, results, cols, strict=True):
        # the same bootstrap over days as `aamcm eval`: ±2σ, paired on the same days against the first
        iv, d = bootstrap_interval(reached, day), bootstrap_difference(reached, day, first_reached, first_day)
        scores.append(iv["mean"])
        print(json.dumps({"candidate": c, "days": f"{days[0]}..{days[-1]}", "flights": int(len(day)),
                          "reached": round(100 * iv["mean"], 2), "reached_2sd": round(50 * (iv["hi"] - iv["lo"]), 2),
                          "loss_of_control": round(100 * float(loc.mean()), 2),
                          **{s: round(100 * float((r["terminal"] == CODE[s]).mean()), 2)
                             for s in ("no_fly", "out_of_energy", "destination")},
                          "minus_first_reached": round(100 * d["mean"], 2),
                          "minus_first_2sd": round(50 * (d["hi"] - d["lo"]), 2)}))
    print(json.dumps({"best": a.candidates[int(np.argmax(scores))]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``aamcm train``: curriculum training of SACD-A or D2MAV-A (docs/cli.md#aamcm-train); see ``docs/training.md``.

Nothing here imports torch: arguments are checked first, and a bad one exits 2 at once.
"""

from __future__ import annotations

import argparse
import math

from sim_server.core.tasks import TASKS
from sim_server.episode import add_turns_option, parse_setting, parse_turns


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a DRL agent (sacd-a, d2mav-a) through the curriculum",
                       description="Train SACD-A or D2MAV-A on the curriculum T1→T5 with transfer of weights, "
                                   "a full evaluation every --eval-every iterations and a checkpoint kept only "
                                   "when the evaluation improves (DIR/<task>/best.pt).")
    p.add_argument("--algo", default=None, metavar="sacd-a|d2mav-a", help="the algorithm (required unless --resume)")
    p.add_argument("--tasks", default=",".join(TASKS), metavar="T1,T2,...",
                   help="curriculum tasks in order (default: %(default)s)")
    p.add_argument("--out", default=None, metavar="DIR", help="run folder (default: runs/<algo>)")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from the last.pt of its last unfinished task")
    p.add_argument("--iterations", default="20000", metavar="N[,TASK=N...]",
                   help="training iterations per task, optionally per named task, e.g. 400,T1=50,T2=50 "
                        "(default: %(default)s, the paper's)")
    p.add_argument("--minutes", default=None, metavar="TASK=M[,...]|M",
                   help="wall-clock budget per task [min]: a task ends at the first iteration past it "
                        "(e.g. T1=5,T5=40; a bare M applies to every task)")
    p.add_argument("--episodes", type=int, default=40, metavar="E",
                   help="parallel episodes stepped together (default: %(default)s, the paper's)")
    p.add_argument("--eval-every", type=int, default=1000, metavar="K",
                   help="full evaluation every K iterations and after the last (default: %(default)s)")
    p.add_argument("--eval-days", type=int, default=10, metavar="D",
                   help="traffic days flown by each evaluation (default: %(default)s)")
    p.add_argument("--train-days", type=int, default=40, metavar="N",
                   help="training draws episodes from the first N days of the training stream, disjoint from "
                        "every evaluation day (default: %(default)s)")
    p.add_argument("--train-hazards", type=int, default=1, metavar="K",
                   help="training episodes place K of each hazard kind the task has (T3+); the evaluations "
                        "keep one of each (default: %(default)s)")
    p.add_argument("--init", default=None, metavar="CKPT",
                   help="start the first task from the weights of CKPT (a best.pt or a shipped policy of the same "
                        "algorithm and network): fine-tuning. The days CKPT saw stay the new checkpoints' "
                        "(inherited_days), so aamcm eval refuses them too; another algorithm or network is refused")
    add_turns_option(p, ". Recorded in every checkpoint; aamcm eval flies the policy only with the same --turns")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.NAME=VALUE",
                   help="ablation of the world or the reward: a dotted config override for every task, repeatable "
                        "(e.g. --set reward.vertiport_alternate=1.0); recorded in every checkpoint")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.add_argument("--device", default=None, metavar="cpu|cuda", help="torch device (default: cpu)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="torch CPU threads (default: 1; 0 = torch's default, all cores)")
    p.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE",
                   help="algorithm hyper-parameter override, repeatable (e.g. --hp gamma=0.995 --hp hidden_dim=128)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", action="store_true", help="metrics.csv only, no TensorBoard scalars")
    # test / quick-run knobs, not part of the documented interface
    p.add_argument("--window-h", type=float, default=None, help=argparse.SUPPRESS)
    p.add_argument("--fleet", type=int, default=None, help=argparse.SUPPRESS)


def _parse_hp(items: list[str]) -> dict[str, str]:
    hp: dict[str, str] = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--hp expects KEY=VALUE, got {item!r}")
        hp[key.strip()] = value.strip()
    return hp


def parse_per_task(text: str | None, flag: str, cast: type, tasks: tuple[str, ...]) -> tuple[object, dict]:
    """``"400,T1=50"`` -> (400, {"T1": 50}); a bare value is the default for every task."""
    default, table = None, {}
    if text is None:
        return None, {}
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            continue
        key, eq, value = item.partition("=")
        try:
            v = cast(value if eq else key)
        except ValueError:
            raise ValueError(f"{flag} expects N or TASK=N items, got {item!r}") from None
        if eq:
            t = key.strip().upper()
            if t not in tasks:
                raise ValueError(f"{flag} names task {key.strip()!r}, not in the curriculum {','.join(tasks)}")
            table[t] = v
        else:
            default = v
    return default, table


def run(args: argparse.Namespace) -> int:
    import shlex
    import sys

    from agent_client.drl import train as T

    progress = not args.no_progress
    if args.resume:
        if T.is_finished(args.resume):
            print(f"{args.resume} holds a finished training run: nothing to resume "
                  f"(its checkpoints are in {args.resume}/<task>/best.pt)")
            return 0
        if args.algo is not None:
            saved, _ = T.read_run_file(args.resume)
            if saved.algo != args.algo:
                raise ValueError(f"{args.resume} is a {saved.algo} run, not {args.algo}")
        summary = T.resume(args.resume, device=args.device, progress=progress, threads=args.threads)
        out = args.resume
    else:
        if args.algo is None:
            raise ValueError("--algo is required (sacd-a or d2mav-a), or --resume DIR")
        tasks = tuple(t.strip().upper() for t in args.tasks.split(",") if t.strip())
        out = args.out or f"runs/{args.algo}"
        iters, task_iters = parse_per_task(args.iterations, "--iterations", int, tasks)
        minutes, task_minutes = parse_per_task(args.minutes, "--minutes", float, tasks)
        if minutes is not None:
            task_minutes = {t: task_minutes.get(t, minutes) for t in tasks}
        overrides = dict(parse_setting(item) for item in args.set)
        if args.turns is not None:
            overrides["turn_deg"] = parse_turns(args.turns)
        targs = T.TrainArgs(algo=args.algo, tasks=tasks, out=out, iterations=20_000 if iters is None else iters,
                            task_iterations=task_iters, task_minutes=task_minutes, episodes=args.episodes,
                            eval_every=args.eval_every, eval_days=args.eval_days, train_days=args.train_days,
                            train_hazards=args.train_hazards, init=args.init, seed=args.seed,
                            device=args.device or "cpu",
                            threads=1 if args.threads is None else args.threads,
                            window_h=args.window_h, fleet=args.fleet, overrides=overrides, progress=progress,
                            tensorboard=not args.no_tensorboard,
                            command=shlex.join(["aamcm", *getattr(args, "argv", sys.argv[1:])]))
        T.check_args(targs)  # before torch is imported
        summary = T.train(targs, T.make_algo_args(args.algo, _parse_hp(args.hp)))
    print(f"{'task':<6} {'best eval (reached a vertiport)':>32} {'at iteration':>13}  started from")
    for task, s in summary.items():
        best = s["best_eval"]
        cell = f"{100 * best:.1f} %" if best is not None and math.isfinite(best) else "-"
        src = s["init_from"]["path"] if s.get("init_from") else "scratch"
        print(f"{task:<6} {cell:>32} {s['best_iteration']:>13}  {src}")
    print(f"checkpoints, metrics.csv and learning_curve.png in {out}")
    return 0

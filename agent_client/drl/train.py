"""Curriculum training of SACD-A or D2MAV-A (paper §Experiment setup), behind ``aamcm train``.

The schedule and its choices: docs/training.md#curriculum-evaluation-and-checkpoints.

For each task of the curriculum (T1 → T5 by default) the learner runs ``iterations`` training iterations on
a :class:`~agent_client.drl.experience.FleetStepper` of ``episodes`` parallel episodes drawn from
``train_days`` traffic days. Every ``eval_every`` iterations (and after the last) the current policy flies
``eval_days`` other days greedily through :func:`~agent_client.local.run_local`; the score is the fraction
of flights that reached a vertiport. As in the paper, a checkpoint is kept only when the evaluation
improves, and the next task starts from the best checkpoint of the one before (transfer of weights).

Layout of a run folder ``DIR``::

    DIR/train.json          the run's TrainArgs and the algorithm's Args (what --resume reads)
    DIR/metrics.csv         one row per iteration, namespaced metric names (charts/..., losses/...)
    DIR/learning_curve.png  rolling-mean flight return and evaluation score, per task
    DIR/<task>/best.pt      weights + Args + task + eval score of the best evaluation of that task
    DIR/<task>/last.pt      everything to resume (weights, optimisers, counters, random states)

torch is imported only when training starts, so bad arguments are refused at once.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import importlib
import json
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim_server.core.config import with_overrides
from sim_server.core.days import DayRange, training_days, validation_days
from sim_server.core.scenario import Scenario, load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.tasks import TASKS, task_config

from .experience import FleetStepper, reached_fraction

log = logging.getLogger(__name__)

ALGOS = {"sacd-a": ("agent_client.drl.sacd", "SACD"), "d2mav-a": ("agent_client.drl.ppo", "PPO")}
CHECKPOINT_FORMAT = "aamcm.checkpoint/1"
INDEX_COLUMNS = ("task", "iteration", "global_iteration", "env_steps", "updates", "wall_s")
COMMON_METRICS = ("charts/episodic_return", "charts/rolling_return", "charts/reached_vertiport", "charts/flights",
                  "charts/eval_reached_vertiport", "charts/eval_flights", "charts/best_eval", "charts/sps",
                  "charts/ups")


@dataclass
class TrainArgs:
    """A curriculum run: what to train, on which traffic, for how long, and where to write it."""

    algo: str = "sacd-a"
    """the algorithm: ``sacd-a`` (SACD with attention) or ``d2mav-a`` (PPO with attention)"""
    tasks: tuple[str, ...] = TASKS
    """curriculum tasks, trained in this order, each starting from the best weights of the one before"""
    out: str = "runs/train"
    """run folder (checkpoints, metrics.csv, learning_curve.png)"""
    iterations: int = 20_000
    """training iterations per task (paper: 20,000)"""
    task_iterations: dict[str, int] = field(default_factory=dict)
    """iterations of a named task instead of ``iterations``, e.g. ``{"T1": 50, "T5": 600}``"""
    task_minutes: dict[str, float] = field(default_factory=dict)
    """wall-clock budget [min] of a named task: the task ends (final evaluation, checkpoints) at the first
    iteration past it, even before its iterations are done; bounds the run's wall time"""
    episodes: int = 40
    """parallel episodes stepped together in one simulation (paper: 40 parallel simulations)"""
    eval_every: int = 1000
    """full evaluation every this many iterations, and after the last (paper: 1,000)"""
    eval_days: int = 10
    """traffic days flown by each evaluation (paper: 10)"""
    eval_placement: str = "busiest"
    """hazard placement of those evaluations: ``busiest``, the static field of ``aamcm eval`` (flown on validation
    days), or ``random_node`` as in training"""
    train_days: int = 40
    """training episodes are drawn from the first N days of the training stream (paper: 40 days); the
    evaluations inside training fly the validation stream (sim_server/core/days.py), never an evaluation day"""
    seed: int = 0
    """seed of the traffic days, the networks and every random draw of the run"""
    device: str = "cpu"
    """torch device: ``cpu`` or ``cuda``"""
    threads: int = 1
    """torch CPU threads; 0 = torch's default (all cores). One was fastest on a shared 2-core machine"""
    window_h: float | None = None
    """episode window [h] instead of the task's 3 h (tests, quick runs)"""
    fleet: int | None = None
    """fleet size instead of the task's 100 aircraft (tests, quick runs)"""
    overrides: dict[str, Any] = field(default_factory=dict)
    """further dotted SimConfig overrides applied to every task, e.g. ``{"reward.action_penalty": -0.01}``"""
    train_hazards: int = 1
    """training episodes place this many of each hazard kind the task has (T3+: loss-of-control fields and
    no-fly zones); the evaluations inside training, and ``aamcm eval``, keep the task's one of each. More
    hazards per episode means more encounters per sample (docs/training.md, "Hazard density")"""
    rolling: int = 100
    """iterations in the rolling mean of the flight return (paper: 100)"""
    save_every: int = 100
    """write last.pt every this many iterations (and at every evaluation and at the end of a task)"""
    progress: bool = True
    """show a tqdm progress bar"""
    tensorboard: bool = True
    """also write the metrics as TensorBoard scalars under ``DIR/tb`` (same names as metrics.csv)"""
    init: str | None = None
    """a checkpoint (a ``best.pt`` or a shipped policy) of the same algorithm and network whose weights
    the first task starts from instead of fresh ones: fine-tuning. Its training and validation days stay the
    run's too (recorded as ``inherited_days``), so ``aamcm eval`` refuses the days it saw as well"""
    command: str = ""
    """the command line that started the run (recorded in every checkpoint)"""

    def iterations_of(self, task: str) -> int:
        return int(self.task_iterations.get(task, self.iterations))

    def minutes_of(self, task: str) -> float | None:
        m = self.task_minutes.get(task)
        return None if m is None else float(m)

    def day_ranges(self) -> tuple[DayRange, DayRange]:
        """(training days, validation days) of this run."""
        return training_days(self.train_days, self.seed), validation_days(self.eval_days, self.seed)

    def training_config(self, task: str) -> Any:
        """The SimConfig of the training episodes of ``task``: the task's, with ``train_hazards`` of each hazard
        kind it places (a task without hazards keeps none)."""
        cfg = task_config(task, **self.sim_overrides())
        if self.train_hazards == 1:
            return cfg
        h = cfg.hazards
        return with_overrides(cfg, **{"hazards.loss_of_control": h.loss_of_control * self.train_hazards,
                                      "hazards.nofly": h.nofly * self.train_hazards})

    def sim_overrides(self) -> dict[str, Any]:
        o: dict[str, Any] = {"record_tracks": False}
        if self.window_h is not None:
            o["traffic.window_h"] = float(self.window_h)
        if self.fleet is not None:
            o["traffic.fleet_size"] = int(self.fleet)
        o.update(self.overrides)
        return o


def check_args(args: TrainArgs) -> None:
    """Refuse a bad run before anything starts: ValueError with the reason."""
    if args.algo not in ALGOS:
        raise ValueError(f"unknown algorithm {args.algo!r}; expected one of {', '.join(ALGOS)}")
    if not args.tasks:
        raise ValueError("no tasks given; expected a list such as T1,T2,T3")
    bad = [t for t in args.tasks if t not in TASKS]
    if bad:
        raise ValueError(f"unknown task(s) {', '.join(bad)}; expected some of {', '.join(TASKS)}")
    if len(set(args.tasks)) != len(args.tasks):
        raise ValueError(f"a task appears twice in {','.join(args.tasks)}")
    for name in ("iterations", "episodes", "eval_every", "eval_days", "train_days", "rolling", "save_every",
                 "train_hazards"):
        if int(getattr(args, name)) < 1:
            raise ValueError(f"{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    for what, table in (("iterations", args.task_iterations), ("minutes", args.task_minutes)):
        for t, v in table.items():
            if t not in args.tasks:
                raise ValueError(f"--{what} names task {t!r}, which is not in the curriculum {','.join(args.tasks)}")
            if not (float(v) > 0 and math.isfinite(float(v))):
                raise ValueError(f"--{what} for {t} must be > 0, got {v}")
    try:
        args.day_ranges()
    except ValueError as e:
        raise ValueError(f"--train-days/--eval-days: {e}") from None
    if args.eval_placement not in ("busiest", "random_node"):
        raise ValueError(f"eval placement must be busiest or random_node, got {args.eval_placement!r}")
    if args.threads < 0:
        raise ValueError(f"threads must be >= 0, got {args.threads}")
    if args.device not in ("cpu", "cuda") and not args.device.startswith("cuda:"):
        raise ValueError(f"unknown device {args.device!r}; expected cpu or cuda")
    if args.window_h is not None and not args.window_h > 0:
        raise ValueError(f"window-h must be > 0, got {args.window_h}")
    if args.fleet is not None and args.fleet < 1:
        raise ValueError(f"fleet must be >= 1, got {args.fleet}")
    for t in args.tasks:  # a bad override or --train-hazards fails here, not after hours of T1
        args.training_config(t)
    if args.init is not None and not Path(args.init).is_file():
        raise ValueError(f"--init {args.init}: no such checkpoint file")


def algo_module(algo: str) -> Any:
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; expected one of {', '.join(ALGOS)}")
    return importlib.import_module(ALGOS[algo][0])


def make_algo_args(algo: str, hp: dict[str, Any] | None = None) -> Any:
    """The algorithm's ``Args`` with ``hp`` overrides (strings are converted to the field's type)."""
    cls = algo_module(algo).Args
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kw: dict[str, Any] = {}
    for k, v in (hp or {}).items():
        if k not in fields:
            raise ValueError(f"unknown {algo} hyper-parameter {k!r}; known: {', '.join(fields)}")
        kw[k] = _convert(v, getattr(cls(), k), k) if isinstance(v, str) else v
    return cls(**kw)


def _convert(text: str, default: Any, name: str) -> Any:
    try:
        if isinstance(default, bool):
            if text.lower() not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError(text)
            return text.lower() in ("1", "true", "yes")
        if default is None:
            return None if text.lower() == "none" else float(text)
        return type(default)(float(text)) if isinstance(default, int) else type(default)(text)
    except ValueError:
        raise ValueError(f"bad value {text!r} for hyper-parameter {name}") from None


# ---------------------------------------------------------------------------------------------- helpers
def weights_digest(weights: dict[str, Any]) -> str:
    """sha256 of every tensor of a (nested) weights dict, in key order: the provenance of a transfer."""
    import torch

    h = hashlib.sha256()

    def walk(prefix: str, obj: Any) -> None:
        if isinstance(obj, dict):
            for k in sorted(obj):
                walk(f"{prefix}/{k}", obj[k])
        elif isinstance(obj, torch.Tensor):
            h.update(prefix.encode())
            h.update(obj.detach().cpu().contiguous().numpy().tobytes())

    walk("", weights)
    return h.hexdigest()


def save_checkpoint(obj: dict[str, Any], path: Path) -> None:
    """``torch.save`` through a temporary file, so a crash mid-write never leaves a broken checkpoint."""
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_checkpoint_file(path: str | Path, device: str = "cpu") -> dict[str, Any]:
    """A checkpoint written by :func:`save_checkpoint` (tensors and plain data only)."""
    import torch

    return torch.load(path, map_location=device, weights_only=True)


def evaluate(policy: Any, algo: str, config: Any, scenario: Scenario, seed: int, days: Sequence[int],
             device: str = "cpu") -> tuple[float, int]:
    """Fly ``days`` with the greedy ``policy`` controlling every aircraft; (fraction reaching a vertiport,
    flights)."""
    from agent_client.agents.base import AgentContext
    from agent_client.local import run_local

    from .agents import D2MAVAgent, SACDAgent

    cls = SACDAgent if algo == "sacd-a" else D2MAVAgent
    sim = Simulation(config, scenario, [EpisodeSpec(seed=seed, day=int(d)) for d in days])
    agent = cls.from_policy(AgentContext(scenario=scenario, task=config.task), policy, device)
    run_local(sim, agent)
    term = sim.log.columns()["terminal"]
    return (reached_fraction(term) if len(term) else 0.0), int(len(term))


class MetricsWriter:
    """``metrics.csv``: a fixed header per algorithm, one row per iteration, empty cells for no value."""

    def __init__(self, path: Path, metrics: Sequence[str]) -> None:
        self.path = path
        self.columns = list(INDEX_COLUMNS) + list(COMMON_METRICS) + [m for m in metrics if m not in COMMON_METRICS]

    def truncate(self, keep: Any) -> None:
        """Keep only the rows for which ``keep(row)`` is true (resume drops rows after the checkpoint)."""
        if not self.path.exists():
            return
        with self.path.open(newline="") as f:
            rows = [r for r in csv.DictReader(f) if keep(r)]
        self._write_all(rows)

    def _write_all(self, rows: list[dict[str, Any]]) -> None:
        with self.path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)

    def write(self, row: dict[str, Any]) -> None:
        new = not self.path.exists()
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: _cell(row.get(k)) for k in self.columns})


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v)


def read_metrics(path: str | Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def task_curves(rows: Sequence[dict[str, str]], task: str, x_of: Callable[[dict[str, str]], float]
                ) -> tuple[list[float], list[float], list[tuple[float, float]]]:
    """Of metrics.csv ``rows``, task ``task``'s (x, rolling return) at every iteration (NaN before the first
    flight ended) and (x, validation score) at its evaluated ones; ``x_of`` reads x from a row (the
    learning curve's iteration, tools/compare_runs.py's transitions)."""
    rs = [r for r in rows if r["task"] == task]
    ret = [float(r["charts/rolling_return"]) if r["charts/rolling_return"] else math.nan for r in rs]
    ev = [(x_of(r), float(r["charts/eval_reached_vertiport"])) for r in rs if r["charts/eval_reached_vertiport"]]
    return [x_of(r) for r in rs], ret, ev


def plot_learning_curve(metrics_csv: Path, out_png: Path, title: str = "") -> None:
    """Rolling-mean flight return (top) and evaluation score (bottom) against iterations, one colour per task."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = read_metrics(metrics_csv)
    fig = Figure(figsize=(9, 6), tight_layout=True)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    for task in tasks:
        x, y, ev = task_curves(rows, task, lambda r: int(r["global_iteration"]))
        (line,) = ax1.plot(x, y, label=task)
        if ev:
            ax2.plot(*zip(*ev, strict=True), marker="o", color=line.get_color(), label=task)
        if x:
            ax1.axvline(x[0], color="0.85", lw=0.8)
            ax2.axvline(x[0], color="0.85", lw=0.8)
    ax1.set_ylabel("flight return, rolling mean")
    ax2.set_ylabel("eval: reached a vertiport")
    ax2.set_xlabel("training iteration (all tasks)")
    ax2.set_ylim(-0.02, 1.02)
    if tasks:
        ax1.legend(loc="best", fontsize="small")
    ax1.set_title(title)
    fig.savefig(out_png, dpi=110)


# ---------------------------------------------------------------------------------------------- the run
def write_run_file(args: TrainArgs, algo_args: Any) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"schema": "aamcm.train/1", "train_args": asdict(args), "algo_args": asdict(algo_args)}
    (out / "train.json").write_text(json.dumps(doc, indent=2) + "\n")


def read_run_file(run_dir: str | Path) -> tuple[TrainArgs, Any]:
    p = Path(run_dir) / "train.json"
    if not p.is_file():
        raise ValueError(f"nothing to resume in {run_dir}: no train.json (not a training run folder)")
    doc = json.loads(p.read_text())
    ta = dict(doc["train_args"])
    ta["tasks"] = tuple(ta["tasks"])
    args = TrainArgs(**ta)
    return args, make_algo_args(args.algo, doc["algo_args"])


def train(args: TrainArgs, algo_args: Any = None) -> dict[str, Any]:
    """Run the curriculum from scratch into ``args.out``; returns a summary per task."""
    check_args(args)
    algo_args = algo_args if algo_args is not None else make_algo_args(args.algo)
    out = Path(args.out)
    if (out / "train.json").exists() and any((out / t / "last.pt").exists() for t in args.tasks):
        if is_finished(out):
            raise ValueError(f"{out} already holds a finished training run; evaluate it "
                             f"(aamcm eval --agents {args.algo}:{out}/{args.tasks[-1]}/best.pt) or use another --out")
        raise ValueError(f"{out} already holds a training run; use --resume {out} or another --out")
    if args.init is not None:  # refused before the run folder is written
        init_checkpoint(args, algo_args)
    write_run_file(args, algo_args)
    metrics = out / "metrics.csv"
    if metrics.exists():
        metrics.unlink()
    return _run(args, algo_args)


def resume(run_dir: str | Path, device: str | None = None, progress: bool | None = None,
           threads: int | None = None) -> dict[str, Any]:
    """Continue the run in ``run_dir`` from the ``last.pt`` of its last unfinished task (its saved TrainArgs
    and Args; only the device, the threads and the progress bar may change)."""
    args, algo_args = read_run_file(run_dir)
    args = dataclasses.replace(args, out=str(run_dir), device=device or args.device,
                               progress=args.progress if progress is None else progress,
                               threads=args.threads if threads is None else threads)
    check_args(args)
    return _run(args, algo_args)


def _run(args: TrainArgs, algo_args: Any) -> dict[str, Any]:
    import torch
    from tqdm import tqdm

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("--device cuda given but torch sees no CUDA device (this torch build is CPU-only?)")
    if args.threads:
        torch.set_num_threads(args.threads)
    mod = algo_module(args.algo)
    out = Path(args.out)
    learner = getattr(mod, ALGOS[args.algo][1])(algo_args, args.device, args.seed)
    writer = MetricsWriter(out / "metrics.csv", mod.METRICS)
    scenario = load_scenario(task_config(args.tasks[0], **args.sim_overrides()).scenario)
    train_range, val_range = args.day_ranges()
    eval_days = list(range(val_range.start, val_range.stop))
    provenance_base = {"command": args.command, "commit": _git_commit(), "training_days": train_range.as_dict(),
                       "validation_days": val_range.as_dict()}
    init_weights, init_source = None, None
    if args.init is not None:
        init_weights, init_source, inherited = init_checkpoint(args, algo_args)
        provenance_base["inherited_days"] = [d.as_dict() for d in inherited]
    summary: dict[str, Any] = {}

    # where the run stands: finished tasks, then the one to (re)start from its last.pt (or afresh)
    start, state, wall_before = 0, None, 0.0
    for i, task in enumerate(args.tasks):
        start = i
        last = out / task / "last.pt"
        if not last.exists():
            break
        state = load_checkpoint_file(last, args.device)
        wall_before = float(state.get("wall_s", 0.0))
        if not state.get("finished"):
            break
        summary[task] = _task_summary(state)
        state, start = None, i + 1
    done_iters = sum(args.iterations_of(t) for t in args.tasks[:start]) + (int(state["iteration"]) if state else 0)
    global_it = done_iters
    wall0 = time.perf_counter() - wall_before
    t_prev = args.tasks[start - 1] if start > 0 else None
    resumed_at = int(state["iteration"]) if state else 0

    def keep(row: dict[str, str]) -> bool:  # metrics rows up to the checkpoint we restart from
        i = args.tasks.index(row["task"]) if row["task"] in args.tasks else len(args.tasks)
        return i < start or (i == start and int(row["iteration"]) <= resumed_at)

    writer.truncate(keep)

    # with wall-clock budgets the iteration count is not known in advance: count, rate and elapsed time only
    total = None if args.task_minutes else sum(args.iterations_of(t) for t in args.tasks)
    bar = tqdm(total=total, initial=done_iters, desc=args.algo, unit="it", disable=not args.progress,
               dynamic_ncols=True)
    board = _tensorboard(out) if args.tensorboard else None
    try:
        for ti in range(start, len(args.tasks)):
            task = args.tasks[ti]
            tdir = out / task
            tdir.mkdir(parents=True, exist_ok=True)
            cfg = args.training_config(task)
            # validation flies the evaluation's static hazard placement (on validation days, never evaluation days)
            val_cfg = task_config(task, **{**args.sim_overrides(), "hazards.placement": args.eval_placement})
            rng = np.random.default_rng(np.random.SeedSequence([args.seed, ti, 7]))
            if state is not None:  # resume inside this task
                learner.load_state_dict(state["learner"])
                rng.bit_generator.state = state["stepper_rng"]
                torch.set_rng_state(state["torch_rng"])
                it0, best, best_it = int(state["iteration"]), float(state["best_score"]), int(state["best_iteration"])
                task_wall0 = float(state.get("task_wall_s", 0.0))
                rolling = deque([float(x) for x in state["rolling"]], maxlen=args.rolling)
                init_from = state.get("init_from")
                log.info("resuming %s at iteration %d", task, it0)
            else:
                init_from = None
                weights = None
                if t_prev is not None:
                    weights, init_from = _transfer_weights(out, t_prev, args.device)
                elif init_weights is not None:  # --init: the first task fine-tunes a given checkpoint
                    weights, init_from = init_weights, dict(init_source)
                learner.start_task(weights)
                if init_from is not None:
                    init_from["digest"] = weights_digest(learner.weights())  # what the learner now holds
                it0, best, best_it = 0, -math.inf, -1
                task_wall0 = 0.0
                rolling = deque(maxlen=args.rolling)
            state = None
            stepper = FleetStepper(cfg, seed=args.seed, days=range(train_range.start, train_range.stop),
                                   n_episodes=args.episodes, rng=rng, scenario=scenario)
            n_iter, budget_s = args.iterations_of(task), args.minutes_of(task)
            task_t0 = time.perf_counter() - task_wall0
            for it in range(it0, n_iter):
                t0 = time.perf_counter()
                steps0, upd0 = learner.env_steps, learner.updates
                m = learner.iterate(stepper)
                dt = max(time.perf_counter() - t0, 1e-9)
                rets, terms = stepper.drain_flights()
                ep_ret = float(rets.mean()) if len(rets) else math.nan
                if len(rets):
                    rolling.append(ep_ret)
                global_it += 1
                row: dict[str, Any] = {
                    "task": task, "iteration": it + 1, "global_iteration": global_it,
                    "env_steps": learner.env_steps, "updates": learner.updates,
                    "charts/episodic_return": ep_ret,
                    "charts/rolling_return": float(np.mean(rolling)) if rolling else math.nan,
                    "charts/reached_vertiport": reached_fraction(terms), "charts/flights": len(rets),
                    "charts/sps": (learner.env_steps - steps0) / dt, "charts/ups": (learner.updates - upd0) / dt,
                    **m,
                }
                task_wall = time.perf_counter() - task_t0
                out_of_time = budget_s is not None and task_wall >= 60.0 * budget_s
                is_last = it + 1 == n_iter or out_of_time
                if out_of_time and it + 1 < n_iter:
                    log.info("%s: wall-clock budget of %.1f min spent at iteration %d of %d", task, budget_s, it + 1,
                             n_iter)
                evaluated = (it + 1) % args.eval_every == 0 or is_last
                if evaluated:
                    score, n_flights = evaluate(learner.policy, args.algo, val_cfg, scenario, args.seed, eval_days,
                                                args.device)
                    row["charts/eval_reached_vertiport"] = score
                    row["charts/eval_flights"] = n_flights
                    if score > best:  # keep a checkpoint only when the evaluation improves (paper)
                        best, best_it = score, it + 1
                        prov = {**provenance_base, "wall_s": round(time.perf_counter() - wall0, 1),
                                "task_wall_s": round(task_wall, 1)}
                        ck = best_checkpoint(learner, args, algo_args, mod, task, it + 1, score, init_from, prov)
                        save_checkpoint(ck, tdir / "best.pt")
                row["charts/best_eval"] = best if best > -math.inf else math.nan
                row["wall_s"] = round(time.perf_counter() - wall0, 3)
                writer.write(row)
                if evaluated or (it + 1) % args.save_every == 0:
                    save_checkpoint({
                        "format": CHECKPOINT_FORMAT, "algo": args.algo, "task": task, "iteration": it + 1,
                        "finished": is_last, "learner": learner.state_dict(), "best_score": best,
                        "best_iteration": best_it, "rolling": list(rolling), "init_from": init_from,
                        "stepper_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                        "wall_s": row["wall_s"], "task_wall_s": round(task_wall, 3), "train_args": asdict(args),
                    }, tdir / "last.pt")
                if board is not None:
                    for k, v in row.items():
                        if "/" in k and isinstance(v, (int, float)) and math.isfinite(float(v)):
                            board.add_scalar(k, float(v), global_it)
                bar.update(1)
                bar.set_postfix_str(f"{task} it {it + 1}/{n_iter} return {row['charts/rolling_return']:.3f} best eval "
                                    + (f"{best:.3f}" if best > -math.inf else "-"))
                if is_last:
                    break
            summary[task] = {"best_eval": best, "best_iteration": best_it, "init_from": init_from}
            plot_learning_curve(out / "metrics.csv", out / "learning_curve.png", f"{args.algo} curriculum")
            t_prev = task
    finally:
        bar.close()
        if board is not None:
            board.close()
    return summary


def _tensorboard(out: Path) -> Any:
    """A TensorBoard SummaryWriter under ``DIR/tb`` (CleanRL's layout), or None if tensorboard is missing."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is in the drl extra; training goes on without it
        log.warning("tensorboard is not installed: metrics go to metrics.csv only (pip install tensorboard)")
        return None
    return SummaryWriter(str(out / "tb"))


def _git_commit() -> str:
    """The commit the code runs from (``+dirty`` if the tree has changes), or ``unknown`` outside a checkout."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def is_finished(run_dir: str | Path) -> bool:
    """True if every task of the run in ``run_dir`` has finished (its last.pt says so)."""
    args, _ = read_run_file(run_dir)
    for t in args.tasks:
        last = Path(run_dir) / t / "last.pt"
        if not last.exists() or not load_checkpoint_file(last).get("finished"):
            return False
    return True


def init_checkpoint(args: TrainArgs, algo_args: Any) -> tuple[dict[str, Any], dict[str, Any], list[DayRange]]:
    """The weights ``--init`` names, where they came from, and every day range their policy has seen.

    Refused (ValueError naming the mismatch) when the checkpoint is of another algorithm or another network
    (``embed_dim``, ``num_heads``, ``hidden_dim``): its weights would not load."""
    from .checkpoints import checkpoint_days

    path = Path(str(args.init))
    try:
        ck = load_checkpoint_file(path, args.device)
    except Exception as e:  # noqa: BLE001 - a truncated file, not a checkpoint, ...: say which file
        first = (str(e).strip().splitlines() or [""])[0]  # torch's messages run to several lines
        raise ValueError(f"--init {path}: not a training checkpoint ({type(e).__name__}: {first})") from None
    if not isinstance(ck, dict) or "weights" not in ck or "model" not in ck:
        raise ValueError(f"--init {path}: not a best.pt or shipped policy (no weights and network to start from)")
    if ck.get("algo") != args.algo:
        raise ValueError(f"--init {path} is a {ck.get('algo')} checkpoint, not {args.algo}")
    want = algo_module(args.algo).model_kwargs(algo_args)
    have = ck.get("model") or {}
    diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v}
    if diff:
        raise ValueError(f"--init {path}: its network differs from this run's: "
                         + ", ".join(f"{k} {a} (checkpoint) vs {b}" for k, (a, b) in diff.items()))
    weights = ck["weights"]
    source = {"task": ck.get("task"), "path": str(path), "iteration": int(ck.get("iteration", 0)),
              "eval_score": float(ck.get("eval_score", math.nan))}
    return weights, source, checkpoint_days(ck)


def _transfer_weights(out: Path, prev: str, device: str) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The weights a task starts from: the best checkpoint of the task before (its last one if none)."""
    best = out / prev / "best.pt"
    if best.exists():
        ck = load_checkpoint_file(best, device)
        return ck["weights"], {"task": prev, "path": f"{prev}/best.pt", "iteration": int(ck["iteration"]),
                               "eval_score": float(ck["eval_score"])}
    last = out / prev / "last.pt"
    if last.exists():
        log.warning("%s has no best.pt (no evaluation scored); transferring its last weights", prev)
        ck = load_checkpoint_file(last, device)
        return ck["learner"]["weights"], {"task": prev, "path": f"{prev}/last.pt", "iteration": int(ck["iteration"]),
                                          "eval_score": math.nan}
    return None, None


def best_checkpoint(learner: Any, args: TrainArgs, algo_args: Any, mod: Any, task: str, iteration: int,
                    score: float, init_from: dict[str, Any] | None = None,
                    provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    """The content of ``best.pt``: the policy (what agents load), every network (what the next task starts
    from), the Args, the task and the evaluation score."""
    return {"format": CHECKPOINT_FORMAT, "algo": args.algo, "task": task, "iteration": iteration,
            "eval_score": score, "eval_metric": "reached_vertiport", "model": mod.model_kwargs(algo_args),
            "policy": learner.policy.state_dict(), "weights": learner.weights(), "args": asdict(algo_args),
            "train_args": asdict(args), "init_from": init_from, "provenance": provenance or {}}


def _task_summary(last: dict[str, Any]) -> dict[str, Any]:
    return {"best_eval": float(last["best_score"]), "best_iteration": int(last["best_iteration"]),
            "init_from": last.get("init_from")}

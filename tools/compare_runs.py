"""Learning curves of several training runs on one figure, against the transitions each had collected.

``aamcm train`` draws one run's curves (``learning_curve.png``, one colour per task, against iterations).
To compare runs that differ in one setting (an ablation), this tool puts one task of every run on the
same axes, one colour per run: the rolling-mean flight return (top) and the validation score (bottom),
against the transitions collected, the budget the runs share (their iterations are not comparable: an
iteration collects as many transitions as there are aircraft in the air).

    python tools/compare_runs.py --task T5 --out docs/figures/x.png "gamma 0.99=runs/a" "gamma 0.995=runs/b"

Each run is ``LABEL=DIR`` (a run folder holding ``metrics.csv``) or ``DIR`` (labelled by its name).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agent_client.drl import train


def parse_run(text: str) -> tuple[str, Path]:
    """``"LABEL=DIR"`` or ``"DIR"`` -> (label, the run's metrics.csv); ValueError naming a missing file."""
    label, eq, folder = text.rpartition("=")
    if not eq:
        label, folder = Path(text).name, text
    metrics = Path(folder) / "metrics.csv"
    if not metrics.is_file():
        raise ValueError(f"{text}: no metrics.csv in {folder} (a run folder of aamcm train)")
    return label, metrics


def task_curves(metrics: Path, task: str) -> tuple[list[float], list[float], list[tuple[float, float]]]:
    """(transitions, rolling return) of every iteration of ``task`` and (transitions, validation score) of
    its evaluated iterations; ValueError when the run never trained ``task``."""
    x, ret, ev = train.task_curves(train.read_metrics(metrics), task, lambda r: float(r["env_steps"]) / 1e6)
    if not x:
        raise ValueError(f"{metrics}: the run has no iteration of task {task}")
    return x, ret, ev


def plot(runs: list[tuple[str, Path]], task: str, out: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 6), tight_layout=True)
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True)
    for label, metrics in runs:
        x, ret, ev = task_curves(metrics, task)
        (line,) = top.plot(x, ret, label=label, lw=1.0)
        if ev:
            bottom.plot(*zip(*ev, strict=True), marker="o", ms=2.5, lw=0.8, color=line.get_color(), label=label)
    top.set_ylabel("flight return, rolling mean")
    top.set_title(f"{task}: one colour per run")
    top.legend(loc="best", fontsize="small")
    bottom.set_ylabel("validation: reached a vertiport")
    bottom.set_xlabel("transitions collected, whole run [millions]")
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=DIR")
    ap.add_argument("--task", default="T5")
    ap.add_argument("--out", required=True, type=Path, help="the figure to write (.png)")
    a = ap.parse_args(argv)
    try:
        runs = [parse_run(r) for r in a.runs]
        plot(runs, a.task, a.out)
    except ValueError as e:
        print(f"compare_runs: {e}", file=sys.stderr)
        return 2
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

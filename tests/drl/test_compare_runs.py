"""tools/compare_runs.py: the curves it reads from runs' metrics.csv (the columns aamcm train writes), the
figure it draws, and the one-line refusals of a folder without metrics or a run without the task."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from agent_client.drl.train import MetricsWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import compare_runs  # noqa: E402


def write_run(folder: Path, rows: list[dict]) -> Path:
    folder.mkdir()
    writer = MetricsWriter(folder / "metrics.csv", ["losses/policy_loss"])
    for r in rows:
        writer.write(r)
    return folder


def row(task: str, it: int, steps: int, ret: float, score: float | None = None) -> dict:
    r = {"task": task, "iteration": it, "global_iteration": it, "env_steps": steps, "updates": it, "wall_s": it,
         "charts/rolling_return": ret}
    if score is not None:
        r["charts/eval_reached_vertiport"] = score
    return r


def test_curves_of_one_task_against_transitions(tmp_path: Path) -> None:
    run = write_run(tmp_path / "a", [row("T4", 1, 1_000_000, 0.1, 0.5), row("T5", 1, 3_000_000, 0.2),
                                     row("T5", 2, 4_500_000, 0.3, 0.9)])
    label, metrics = compare_runs.parse_run(f"gamma 0.99={run}")
    assert label == "gamma 0.99"
    x, ret, ev = compare_runs.task_curves(metrics, "T5")
    assert x == [3.0, 4.5] and ret == [0.2, 0.3]  # only T5's rows, transitions in millions
    assert ev == [(4.5, 0.9)]  # only the evaluated iterations
    assert compare_runs.parse_run(str(run))[0] == "a"  # no label: the folder's name


def test_draws_a_figure_and_refuses_what_it_cannot_read(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    a = write_run(tmp_path / "a", [row("T5", 1, 1_000, 0.2, 0.8), row("T5", 2, 2_000, 0.3, 0.85)])
    b = write_run(tmp_path / "b", [row("T5", 1, 1_500, 0.1, 0.7)])
    out = tmp_path / "cmp.png"
    assert compare_runs.main([f"A={a}", f"B={b}", "--task", "T5", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "empty").mkdir()
    assert compare_runs.main([str(tmp_path / "empty"), "--out", str(tmp_path / "x.png")]) == 2
    assert "no metrics.csv" in capsys.readouterr().err
    assert compare_runs.main([str(a), "--task", "T3", "--out", str(tmp_path / "y.png")]) == 2
    assert "no iteration of task T3" in capsys.readouterr().err

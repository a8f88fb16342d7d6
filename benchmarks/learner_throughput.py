"""Throughput of the two DRL learners: gradient updates, samples and collection per second of wall time.

    PYTHONPATH=. python benchmarks/learner_throughput.py [--task T5] [--episodes 4] [--seconds 4] [--repeat 3]
                                                         [--baseline GIT_REF] [--compile [sacd|ppo|both]]
                                                         [--autocast]

Prints ONE JSON line. One torch thread, default networks and hyper-parameters (``sacd.Args``, ``ppo.Args``),
the task's traffic on ``--episodes`` episodes stepped together (``FleetStepper``), timed after the first
departures (``--warmup`` decision steps; T5 at 4 episodes then has ~290 aircraft airborne).

* ``sacd_updates_per_s``: ``SACD.update()`` calls per second, batch 256, on a replay buffer filled by the
  collection below (critics, actor, temperature, Polyak averaging: everything one update does);
* ``ppo_samples_per_s``: transitions per second through ``PPO.update`` (``update_epochs`` epochs of
  ``minibatch_size`` minibatches) on one collected rollout; ``ppo_updates_per_s`` the minibatch steps;
* ``*_collect_env_steps_per_s``: aircraft transitions per second of ``iterate()`` with the learning part
  switched off: SACD-A collection samples from the actor (as after ``learning_starts``) into the buffer,
  D2MAV-A collection is the rollout (policy and value forward, GAE) without ``PPO.update``.

``sacd_update_gflop`` / ``ppo_minibatch_gflop`` are the FLOPs of one update / minibatch step, forward and
backward, as torch's FLOP counter counts them (eager code only); with ``matmul_gflops``, this core's rate on a
4,096 × 256 by 256 × 256 product (measured by the parent), they give ``*_floor_updates_per_s``, the rate if
every FLOP ran at that product's speed, and ``*_fraction_of_matmul_rate``, how near the measured rate is.
``matmul_gflops_by_path`` times the product on each kernel path torch offers here (``benchmarks.workers.
MATMUL_PATHS``: float32 through MKL, which ``matmul_gflops`` is, float32 through oneDNN, bfloat16 through oneDNN)
and ``*_floor_updates_per_s_by_path`` gives the floor at each.

The machine this runs on is shared and noisy, so ``--baseline REF`` measures the code of git ``REF``
(``git archive`` into a temporary folder) the same way, alternating baseline and current in fresh
subprocesses ``--repeat`` times, and reports the medians of both and their ratio (``speedup``). Without
it only the current code is measured. The load average before and after is part of the output.
``--cpu-time`` divides by the process's CPU seconds instead of wall seconds (one torch thread, so one core):
the rate an idle core gives, much less sensitive to other jobs on the machine than the wall rate.
``--compile [sacd|ppo|both]`` sets the learners' ``compile`` hyper-parameter (``torch.compile`` of the update
step's networks) for the current code only (the baseline runs as it is); the compiling is done by untimed
warm-up calls and reported as ``sacd_compile_s`` / ``ppo_compile_s`` (wall seconds: it runs in compiler
subprocesses too, and a warm inductor cache from an earlier run shortens it). ``--autocast`` runs the current
code's updates under bfloat16 autocast (``torch.autocast("cpu", dtype=torch.bfloat16)``; collection untouched):
what lower precision would buy, measured, not a setting of the learners (it changes their numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("sacd_updates_per_s", "ppo_samples_per_s", "ppo_updates_per_s", "sacd_collect_env_steps_per_s",
        "ppo_collect_env_steps_per_s")


CLOCK = time.perf_counter  # or time.process_time (--cpu-time): CPU seconds of this one-threaded process


def _timed(fn: Any, seconds: float, min_calls: int = 3) -> tuple[int, float]:
    """Call ``fn`` until ``seconds`` have passed on :data:`CLOCK` (at least ``min_calls`` times); (calls, elapsed)."""
    calls, t0 = 0, CLOCK()
    while calls < min_calls or CLOCK() - t0 < seconds:
        fn()
        calls += 1
    return calls, CLOCK() - t0


def measure(task: str, episodes: int, warmup: int, seconds: float, seed: int,
            compile_nets: str | None = None, autocast: bool = False) -> dict[str, float]:
    """One measurement of the code that ``agent_client`` resolves to in this process (``autocast``: every update
    under ``torch.autocast("cpu", dtype=torch.bfloat16)``)."""
    import contextlib

    import numpy as np
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from agent_client.drl.experience import FleetStepper
    from agent_client.drl.ppo import PPO
    from agent_client.drl.ppo import Args as PPOArgs
    from agent_client.drl.sacd import SACD
    from agent_client.drl.sacd import Args as SACDArgs
    from sim_server.core.actions import NO_ACTION
    from sim_server.core.tasks import task_config

    torch.set_num_threads(1)
    cfg = task_config(task)

    def precision() -> Any:
        return torch.autocast("cpu", dtype=torch.bfloat16) if autocast else contextlib.nullcontext()

    def fresh_stepper() -> FleetStepper:
        st = FleetStepper(cfg, seed=seed, days=range(40), n_episodes=episodes, rng=np.random.default_rng(seed))
        for _ in range(warmup):
            st.step(np.full(len(st.slots), NO_ACTION))
        return st

    out: dict[str, float] = {}
    # ---- SACD-A: collection with the actor sampling (no learning), then updates on that buffer
    # older code has no such hyper-parameter: only passed when set
    sacd_extra = {"compile": True} if compile_nets in ("sacd", "both") else {}
    ppo_extra = {"compile": True} if compile_nets in ("ppo", "both") else {}
    sacd = SACD(SACDArgs(num_steps=8, learning_starts=10**12, buffer_size=200_000, **sacd_extra), seed=seed)
    sacd.updates = 1  # as after learning_starts: actions come from the actor, not uniform
    st = fresh_stepper()
    out["airborne"] = float(len(st.slots))
    sacd.iterate(st)  # warm the kernels
    e0 = sacd.env_steps
    _, dt = _timed(lambda: sacd.iterate(st), seconds)
    out["sacd_collect_env_steps_per_s"] = (sacd.env_steps - e0) / dt
    t0 = time.perf_counter()

    def sacd_update() -> None:
        with precision():
            sacd.update()

    sacd_update()  # warm-up (with --compile: the compiling)
    if sacd_extra:
        sacd_update()
        out["sacd_compile_s"] = time.perf_counter() - t0
    n, dt = _timed(sacd_update, seconds)
    out["sacd_updates_per_s"] = n / dt
    if not sacd_extra:  # the arithmetic of one update, forward and backward (torch's own FLOP counter)
        with FlopCounterMode(display=False) as flops:
            sacd_update()
        out["sacd_update_gflop"] = flops.get_total_flops() / 1e9

    # ---- D2MAV-A: rollout without the update, then the update on one rollout
    ppo = PPO(PPOArgs(**ppo_extra), seed=seed)
    captured: dict[str, Any] = {}
    eager_update = ppo.update

    def real_update(*batch: Any) -> dict[str, float]:
        with precision():
            return eager_update(*batch)

    def capture(*batch: Any) -> dict[str, float]:
        captured["batch"] = batch
        return {}

    ppo.update = capture  # type: ignore[method-assign]
    st = fresh_stepper()
    ppo.iterate(st)  # warm-up; keeps a rollout for the update below
    e0 = ppo.env_steps
    _, dt = _timed(lambda: ppo.iterate(st), seconds, min_calls=1)
    out["ppo_collect_env_steps_per_s"] = (ppo.env_steps - e0) / dt
    batch = captured["batch"]
    n_rows = len(batch[0])
    if ppo_extra:  # compile outside the timing: one update (every minibatch size of this rollout)
        t0 = time.perf_counter()
        real_update(*batch)
        out["ppo_compile_s"] = time.perf_counter() - t0
    u0 = ppo.updates
    calls, dt = _timed(lambda: real_update(*batch), seconds, min_calls=1)
    out["ppo_samples_per_s"] = calls * ppo.args.update_epochs * n_rows / dt
    out["ppo_updates_per_s"] = (ppo.updates - u0) / dt
    out["ppo_rollout_rows"] = float(n_rows)
    if not ppo_extra:
        u0 = ppo.updates
        with FlopCounterMode(display=False) as flops:
            real_update(*batch)
        out["ppo_minibatch_gflop"] = flops.get_total_flops() / 1e9 / max(1, ppo.updates - u0)
    return out


def checkout_tree(ref: str, dest: Path) -> tuple[Path, str]:
    """The files of git ``ref`` of this repository under ``dest`` (``git archive``); (dest, "REF (short sha)")."""
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref], capture_output=True, check=False)
    if archive.returncode:
        raise SystemExit(f"cannot read git ref {ref!r}: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", ref], capture_output=True, text=True,
                            check=True).stdout.strip()
    return dest, f"{ref} ({commit})"


def _run_worker(pythonpath: Path, a: argparse.Namespace, compile_nets: str | None = None,
                autocast: bool = False) -> dict[str, float]:
    # imported here, in the parent only: a worker runs with a baseline tree first on its path, which may predate it
    from benchmarks.workers import run_json_worker

    argv = ["--worker", "--task", a.task, "--episodes", str(a.episodes), "--warmup", str(a.warmup),
            "--seconds", str(a.seconds), "--seed", str(a.seed)]
    argv += ["--cpu-time"] * a.cpu_time + (["--compile", compile_nets] if compile_nets else [])
    argv += ["--autocast"] * autocast
    return run_json_worker(__file__, argv, pythonpath, str(pythonpath))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="T5")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--warmup", type=int, default=150, help="untimed decision steps first (departures ramp up)")
    p.add_argument("--seconds", type=float, default=4.0, help="timed seconds per quantity")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baseline", metavar="GIT_REF", help="also measure this commit, alternating with the current code")
    p.add_argument("--cpu-time", action="store_true",
                   help="rates per CPU second of the (one-threaded) process instead of per wall second: on a "
                        "machine shared with other jobs this is what an idle core would give")
    p.add_argument("--compile", nargs="?", const="both", choices=("sacd", "ppo", "both"),
                   help="torch.compile the update step's networks (hyper-parameter compile=true) of the current "
                        "code, for SACD-A, D2MAV-A or both (default both)")
    p.add_argument("--autocast", action="store_true",
                   help="run the current code's updates under bfloat16 autocast (torch.autocast on the CPU): other "
                        "numbers than the learners compute, so a measurement, not a setting of theirs")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        global CLOCK
        CLOCK = time.process_time if a.cpu_time else time.perf_counter
        print(json.dumps(measure(a.task, a.episodes, a.warmup, a.seconds, a.seed, a.compile, a.autocast)))
        return

    load0 = os.getloadavg()
    result: dict[str, Any] = {"task": a.task, "episodes": a.episodes, "seconds": a.seconds, "repeat": a.repeat,
                              "torch_threads": 1, "clock": "process_time" if a.cpu_time else "wall",
                              "compile": a.compile, "autocast_bf16": a.autocast}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"current": ROOT}
        if a.baseline:
            base, result["baseline_ref"] = checkout_tree(a.baseline, Path(tmp) / "baseline")
            trees = {"baseline": base, "current": ROOT}
        runs: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
        for _ in range(a.repeat):
            for name, tree in trees.items():
                current = name == "current"
                runs[name].append(_run_worker(tree, a, compile_nets=a.compile if current else None,
                                              autocast=a.autocast and current))
    from benchmarks.workers import matmul_rates

    rates = result["matmul_gflops_by_path"] = matmul_rates()
    rate = result["matmul_gflops"] = rates["aten"]
    for name, rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        target = result if name == "current" else result.setdefault("baseline", {})
        target.update({k: round(v, 3 if k.endswith("_gflop") else 1) for k, v in med.items()})
        # the arithmetic floor: the update at the matrix product's rate, and how near the measured rate is to it
        for algo, per_s, gflop in (("sacd", "sacd_updates_per_s", "sacd_update_gflop"),
                                   ("ppo", "ppo_updates_per_s", "ppo_minibatch_gflop")):
            if gflop in med:
                target[f"{algo}_floor_updates_per_s"] = round(rate / med[gflop], 1)
                target[f"{algo}_fraction_of_matmul_rate"] = round(med[per_s] * med[gflop] / rate, 3)
                target[f"{algo}_floor_updates_per_s_by_path"] = {
                    path: None if r is None else round(r / med[gflop], 1) for path, r in rates.items()}
        target["range"] = {k: [round(min(r[k] for r in rs), 1), round(max(r[k] for r in rs), 1)] for k in KEYS}
    if a.baseline:
        result["speedup"] = {k: round(result[k] / result["baseline"][k], 2) for k in KEYS}
    result["loadavg_before_after"] = [round(load0[0], 2), round(os.getloadavg()[0], 2)]
    print(json.dumps(result))


if __name__ == "__main__":
    main()

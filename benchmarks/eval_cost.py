"""Evaluation cost of agents, in CPU seconds per traffic day, measured side by side in one run.

    PYTHONPATH=. python benchmarks/eval_cost.py [--agents heuristic,d2mav-a] [--task T5] [--days 1]
                                                [--repeat 1] [--baseline GIT_REF] [--profile AGENT]

Prints ONE JSON line. Each agent flies days ``0..days-1`` of seed 0 through
``agent_client.cli.eval.run_chunk`` (what one ``aamcm eval`` worker does for a chunk), in a fresh
subprocess with one torch / BLAS thread, and the cost is that subprocess's CPU seconds for the chunk
(``time.process_time``, so other jobs on a shared machine barely move it) divided by the days; a 3-min
chunk flown first, untimed, takes the one-off costs of a worker (imports, loading the compiled kernels and
the checkpoint) out of the figure. With
``--repeat`` > 1 the agents alternate and the medians are reported. ``ratio`` is each agent's cost over the
first agent's (so with the default order, ``d2mav-a`` / ``heuristic``); ``aircraft_steps`` is the number of
(aircraft, decision step) pairs the agent was asked to act on, the same for every agent only while their
flights end at the same times; ``ratio_per_aircraft_step`` compares the cost per such pair. ``--days`` is
also the batch: a chunk of D days is one simulation of D episodes, so the agent acts on D times as many
aircraft per call (``aamcm eval`` flies chunks of up to 25 days). ``--baseline REF`` measures the code of
git ``REF`` the same way (``git archive``, alternating with the current code).

``--stages`` also splits a DRL agent's ``act`` into the stages of its forward pass
(``GreedyPolicy.logits``'s clock), counts the forward pass's multiply-adds per row
(``GreedyPolicy.multiply_adds``) and times a 4,096 × 256 by 256 × 256 matrix product on this core: the
**floor** is what a day would cost if the network ran at that product's rate and nothing else changed
(``network_floor_us_per_row``; ``floor_ratio_per_aircraft_step`` against the first agent's cost per
aircraft-step), the bound below which no kernel work on this network brings acting. The product is timed on
each kernel path torch offers here (``benchmarks.workers.MATMUL_PATHS``: float32 through MKL, float32 through
oneDNN, bfloat16 through oneDNN); ``matmul_gflops`` is the first (what ``a @ b`` runs), the ``*_by_path``
figures give the floor at each, and ``parity_gflops`` is the rate the forward pass would need for a day to cost
no more per aircraft-step than the first agent's (``null`` when even a free forward pass would not).

``--profile AGENT`` runs one chunk of that agent under cProfile in this process instead and prints the
top functions by cumulative time (to stderr) before the JSON line.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def job(agent: str, task: str, days: int) -> dict[str, Any]:
    """The chunk description ``run_chunk`` takes (the defaults of ``aamcm eval``)."""
    return {"index": 0, "agent": agent, "days": list(range(days)), "task": task, "energy": (20.0, 250.0),
            "seed": 0, "scenario": "nyc", "window_h": None, "zero_population": False}


def measure(agent: str, task: str, days: int, stages: bool = False) -> dict[str, Any]:
    """CPU seconds of one ``run_chunk`` of ``agent`` in this process (after building the agent once)."""
    import torch

    from agent_client import local
    from agent_client.cli.eval import run_chunk

    torch.set_num_threads(1)
    from agent_client.agents import base

    # untimed first: imports, the compiled kernels' cache, the agent's checkpoint (once per eval worker)
    run_chunk({**job(agent, task, 1), "window_h": 0.05}, progress=lambda _x: None)
    steps, parts = [0], {"observe": 0.0, "act": 0.0}
    real_batch = local.observation_batch

    def counting(sim: Any, slots: Any) -> Any:
        t = time.process_time()
        steps[0] += len(slots)
        try:
            return real_batch(sim, slots)
        finally:
            parts["observe"] += time.process_time() - t

    acts: dict[type, Any] = {}

    def timed_act(self: Any, batch: Any) -> Any:
        t = time.process_time()
        try:
            return acts[type(self)](self, batch)
        finally:
            parts["act"] += time.process_time() - t

    from agent_client.agents import make_agent

    cls = type(make_agent(agent, base.AgentContext(_scenario(), task)))
    acts[cls] = cls.act
    cls.act = timed_act  # type: ignore[method-assign]
    local.observation_batch = counting  # type: ignore[assignment]
    from agent_client.drl.attention import VP_FEATURES
    from agent_client.drl.inference import GreedyPolicy
    from sim_server.core.features import VP_SLICE

    real_logits, stage_s, forward = GreedyPolicy.logits, {}, {"rows": 0, "calls": 0, "multiply_adds": 0}

    def staged_logits(self: GreedyPolicy, obs: Any, clock: Any = None) -> Any:
        last = [time.process_time()]

        def tick(stage: str) -> None:
            now = time.process_time()
            stage_s[stage] = stage_s.get(stage, 0.0) + now - last[0]
            last[0] = now

        forward["rows"] += len(obs)
        forward["calls"] += 1
        if not forward["multiply_adds"]:  # once: the network and the scenario's vertiports do not change
            forward["multiply_adds"] = self.multiply_adds((obs.shape[1] - VP_SLICE.start) // VP_FEATURES)
        return real_logits(self, obs, clock=tick)

    if stages:
        GreedyPolicy.logits = staged_logits  # type: ignore[method-assign]
    t0, w0 = time.process_time(), time.perf_counter()
    try:
        out = run_chunk(job(agent, task, days), progress=lambda _x: None)
    finally:
        cls.act, local.observation_batch = acts[cls], real_batch  # type: ignore[method-assign]
        GreedyPolicy.logits = real_logits  # type: ignore[method-assign]
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    result: dict[str, Any] = {
        "cpu_s_per_day": cpu / days, "wall_s_per_day": wall / days,
        "observe_cpu_s_per_day": parts["observe"] / days, "act_cpu_s_per_day": parts["act"] / days,
        "aircraft_steps_per_day": steps[0] / days, "us_per_aircraft_step": 1e6 * cpu / max(1, steps[0]),
        "flights": float(len(out["terminal"]))}
    if stages and forward["rows"]:
        result.update({
            "stages_us_per_row": {k: round(1e6 * v / forward["rows"], 3) for k, v in stage_s.items()},
            "rows_per_call": round(forward["rows"] / forward["calls"], 1),
            "multiply_adds_per_row": forward["multiply_adds"], "forward_rows_per_day": forward["rows"] / days})
    return result


def _scenario() -> Any:
    from sim_server.core.scenario import load_scenario

    return load_scenario("nyc")


def _run_worker(agent: str, a: argparse.Namespace, tree: Path = ROOT) -> dict[str, float]:
    # imported here, in the parent only: a worker runs with a baseline tree first on its path, which may predate it
    from benchmarks.workers import run_json_worker

    stages = a.stages and tree == ROOT  # the stages' clock is this code's (a baseline tree runs as it is)
    return run_json_worker(__file__, ["--worker", agent, "--task", a.task, "--days", str(a.days)]
                           + (["--stages"] if stages else []), tree, agent)


def _median(values: list[Any]) -> Any:
    """Median of the repeats' figures, key by key for a dict of figures."""
    if isinstance(values[0], dict):
        return {k: _median([v[k] for v in values]) for k in values[0]}
    return round(statistics.median(values), 3)


def _outside_us_per_aircraft_step(r: dict[str, Any]) -> float:
    """A repeat's measured cost per aircraft-step outside the forward pass (simulator, observations, the rest)."""
    forward_s = sum(r["stages_us_per_row"].values()) * r["forward_rows_per_day"] / 1e6
    return 1e6 * (r["cpu_s_per_day"] - forward_s) / r["aircraft_steps_per_day"]


def _forward_flop_per_aircraft_step(r: dict[str, Any]) -> float:
    return 2 * r["multiply_adds_per_row"] * r["forward_rows_per_day"] / r["aircraft_steps_per_day"]


def _floor_us_per_aircraft_step(rs: list[dict[str, Any]], gflops: float | None) -> float | None:
    """Median over repeats of a day's cost per aircraft-step with the network at the matrix-product rate
    ``gflops``: the measured cost outside the forward pass plus the forward pass's multiply-adds at that rate."""
    if gflops is None or any("multiply_adds_per_row" not in r for r in rs):
        return None
    return statistics.median(_outside_us_per_aircraft_step(r) + _forward_flop_per_aircraft_step(r) / (gflops * 1e3)
                             for r in rs)


def _parity_gflops(rs: list[dict[str, Any]], ref_us: float) -> float | None:
    """The matrix-product rate [GFLOP/s] at which the forward pass would bring a day to ``ref_us`` per
    aircraft-step (median over repeats); ``None`` when the cost outside the forward pass alone exceeds it."""
    rates = []
    for r in rs:
        room_us = ref_us - _outside_us_per_aircraft_step(r)
        if room_us <= 0:
            return None
        rates.append(_forward_flop_per_aircraft_step(r) / room_us / 1e3)
    return statistics.median(rates)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", default="heuristic,d2mav-a", help="comma-separated agent kinds (first = reference)")
    p.add_argument("--task", default="T5")
    p.add_argument("--days", type=int, default=1, help="traffic days per measurement (one chunk)")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--baseline", metavar="GIT_REF", help="also measure the code of this commit (alternating)")
    p.add_argument("--stages", action="store_true", help="split a DRL agent's act into its forward pass's stages "
                   "and print the arithmetic floor (see the module docstring)")
    p.add_argument("--profile", metavar="AGENT", help="profile one chunk of AGENT with cProfile (stderr)")
    p.add_argument("--worker", metavar="AGENT", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        print(json.dumps(measure(a.worker, a.task, a.days, a.stages)))
        return
    if a.profile:
        prof = cProfile.Profile()
        prof.enable()
        r = measure(a.profile, a.task, a.days)
        prof.disable()
        pstats.Stats(prof, stream=sys.stderr).sort_stats("cumulative").print_stats(45)
        print(json.dumps({"agent": a.profile, **r}))
        return
    agents = [s.strip() for s in a.agents.split(",") if s.strip()]
    load0 = os.getloadavg()
    result: dict[str, Any] = {"task": a.task, "days": a.days, "repeat": a.repeat, "torch_threads": 1,
                              "clock": "process_time"}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"current": ROOT}
        if a.baseline:
            from benchmarks.learner_throughput import checkout_tree

            base, result["baseline_ref"] = checkout_tree(a.baseline, Path(tmp) / "baseline")
            trees = {"baseline": base, "current": ROOT}
        runs: dict[tuple[str, str], list[dict[str, float]]] = {(t, g): [] for t in trees for g in agents}
        for _ in range(a.repeat):
            for tree, path in trees.items():
                for agent in agents:
                    runs[tree, agent].append(_run_worker(agent, a, path))
    if a.stages:
        from benchmarks.workers import matmul_rates

        rates = result["matmul_gflops_by_path"] = matmul_rates()
        gflops = result["matmul_gflops"] = rates["aten"]
    for tree in trees:
        target = result if tree == "current" else result.setdefault("baseline", {})
        for agent in agents:
            rs = runs[tree, agent]
            target[agent] = {k: _median([r[k] for r in rs]) for k in rs[0]}
            target[agent]["cpu_range"] = [round(min(r["cpu_s_per_day"] for r in rs), 3),
                                          round(max(r["cpu_s_per_day"] for r in rs), 3)]
        ref = target[agents[0]]
        target["ratio"] = {g: round(target[g]["cpu_s_per_day"] / ref["cpu_s_per_day"], 3) for g in agents}
        target["ratio_per_aircraft_step"] = {g: round(target[g]["us_per_aircraft_step"] / ref["us_per_aircraft_step"],
                                                      3) for g in agents}
        for g in agents:
            floor = _floor_us_per_aircraft_step(runs[tree, g], gflops) if a.stages else None
            if floor is not None:
                target[g]["network_floor_us_per_row"] = round(2 * target[g]["multiply_adds_per_row"] / gflops / 1e3, 3)
                target[g]["floor_us_per_aircraft_step"] = round(floor, 3)
                ratios = target.setdefault("floor_ratio_per_aircraft_step", {})
                ratios[g] = round(floor / ref["us_per_aircraft_step"], 3)
                by_path = target.setdefault("floor_ratio_per_aircraft_step_by_path", {})
                for path, rate in rates.items():
                    f = _floor_us_per_aircraft_step(runs[tree, g], rate)
                    by_path.setdefault(path, {})[g] = None if f is None else round(f / ref["us_per_aircraft_step"], 3)
                parity = _parity_gflops(runs[tree, g], ref["us_per_aircraft_step"])
                target[g]["outside_forward_us_per_aircraft_step"] = _median(
                    [_outside_us_per_aircraft_step(r) for r in runs[tree, g]])
                target[g]["parity_gflops"] = None if parity is None else round(parity, 1)
    result["loadavg_before_after"] = [round(load0[0], 2), round(os.getloadavg()[0], 2)]
    print(json.dumps(result))


if __name__ == "__main__":
    main()

"""What a training checkpoint says about its policy's data: the traffic days it was trained and selected on, and
the action set (heading change of the turning actions) it learned to use.

Its own module because both sides need it: :mod:`agent_client.drl.train` writes the provenance into the
checkpoints and the agents (:mod:`agent_client.drl.agents`) read it back, so that ``aamcm eval`` can refuse to
evaluate a policy on days it has seen.
"""

from __future__ import annotations

from typing import Any

from protocol.vocabulary import TURN_DEG
from sim_server.core.days import DayRange


def checkpoint_days(ckpt: dict[str, Any]) -> list[DayRange]:
    """The traffic days a checkpoint's policy was trained and selected on (training and validation streams, and
    those of the checkpoint it was fine-tuned from).
    Checkpoints written before the day streams trained on days 0..train_days-1 and validated on the days after."""
    prov = ckpt.get("provenance") or {}
    if "training_days" in prov:
        # a fine-tuned policy (aamcm train --init) has also seen every day its starting checkpoint saw
        inherited = [DayRange.from_dict(d) for d in prov.get("inherited_days", [])]
        return [DayRange.from_dict(prov["training_days"]), DayRange.from_dict(prov["validation_days"]), *inherited]
    ta = ckpt.get("train_args") or {}
    seed, n, e = int(ta.get("seed", 0)), int(ta.get("train_days", 40)), int(ta.get("eval_days", 10))
    return [DayRange(seed, 0, n), DayRange(seed, n, n + e)]


def checkpoint_turns(ckpt: dict[str, Any]) -> tuple[float, ...]:
    """The heading changes [deg per decision step] of actions 0..4 the policy was trained with: its run's
    ``turn_deg`` override (``aamcm train --turns``), else the paper's."""
    overrides = (ckpt.get("train_args") or {}).get("overrides") or {}
    return tuple(float(d) for d in overrides.get("turn_deg", TURN_DEG))

"""tools/nofly_encounters.py: what an agent saw of the daily no-fly zone and what it did, on a short day."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("nofly_encounters", ROOT / "tools" / "nofly_encounters.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_encounters_are_counted_consistently_with_the_observation(capsys) -> None:
    tool = _tool()
    assert tool.main(["--agents", "heuristic", "--days", "1", "--window-h", "0.75", "--json"]) == 0
    out, err = capsys.readouterr()
    assert "read less than the zone's own P_H" not in err  # the observation's P_H is never below the zone's own
    doc = json.loads(out.strip().splitlines()[-1])
    s = doc["agents"]["heuristic"]
    assert s["saw_zone"] > 0 and s["flights"] > s["saw_zone"]
    # every flight that ended in the zone saw it first; the outcome table adds up
    assert s["no_fly_unseen"] == 0 and s["saw_then_no_fly"] == s["no_fly_all"]
    assert sum(b["saw"] for b in s["by_sight_distance"].values()) == s["saw_zone"]
    assert sum(b["no_fly"] for b in s["by_sight_distance"].values()) == s["saw_then_no_fly"]
    assert s["no_fly"]["flights"] + s["avoided"]["flights"] == s["saw_zone"]
    # the kinematic test: a turn at the vehicle's 6-9 deg/s gets out at least as often as one at 1 deg/s
    bins = s["by_sight_distance"].values()
    assert all(b["escapable_action_rate"] <= b["escapable_vehicle_rate"] <= b["saw"] for b in bins)
    assert sum(b["escapable_vehicle_rate"] for b in bins) > 0
    # the heuristic answers a zone with a reroute, never with a heading action
    assert s["avoided"]["any_reroute"] > 0.9 and s["avoided"]["any_heading_change"] == 0
    assert doc["beta"] == 0.2 and doc["nofly_zones_per_day"] == 1
    # the table form prints the same counts
    assert tool.main(["--agents", "heuristic", "--days", "1", "--window-h", "0.75"]) == 0
    assert f"{s['saw_zone']} saw the zone" in capsys.readouterr().out

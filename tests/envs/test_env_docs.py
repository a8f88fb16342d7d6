"""Every Python block of docs/gym.md runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "gym.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_doc_has_the_examples() -> None:
    text = "\n".join(BLOCKS)
    assert len(BLOCKS) >= 3
    assert "PPO(" in text and ".learn(" in text and "parallel_env(" in text and "CMVectorEnv(" in text


@pytest.mark.parametrize("i", range(len(BLOCKS)))
def test_doc_block_runs(i: int, capsys, tmp_path, monkeypatch) -> None:
    if "stable_baselines3" in BLOCKS[i]:
        pytest.importorskip("stable_baselines3")
        monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))  # not an empty folder per run in the system's /tmp
    exec(compile(BLOCKS[i], f"{DOC.name}[block {i}]", "exec"), {"__name__": "__doc_example__"})
    assert capsys.readouterr().out.strip()  # each example prints its result


def test_make_with_module_prefix() -> None:
    import gymnasium as gym

    env = gym.make("agent_client:aamcm/CM-T1-v0", overrides={"traffic.fleet_size": 5, "traffic.window_h": 0.1})
    obs, info = env.reset(seed=0)
    assert obs.shape == (128,) and info["flight"].startswith("AC")

"""``aamcm view`` on bad input: one line, exit status 2."""

from __future__ import annotations

import pytest

from tests.clikit import run_cli


@pytest.mark.parametrize("args, says", [
    ((), "give a recording FILE.mcap, or --sim-id"),
    (("--sim-id", "s1"), "--connect ENDPOINT is required"),
    (("x.mcap", "--sim-id", "s1"), "not both"),
    (("--sim-id", "s1", "--connect", "tcp/127.0.0.1:1", "--rate", "20"), "--rate must be in (0, 10]"),
    (("--sim-id", "s1", "--connect", "tcp/127.0.0.1:1", "--port", "70000"), "--port must be in"),
    (("/nonexistent/session.mcap",), "no such file"),
])
def test_bad_usage(args, says, capsys) -> None:
    r = run_cli(capsys, "view", *args)
    assert r.returncode == 2, r.stderr
    assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_not_a_recording(tmp_path, capsys) -> None:
    p = tmp_path / "x.mcap"
    p.write_text("hello")
    r = run_cli(capsys, "view", str(p))
    assert r.returncode == 2 and "not an MCAP file" in r.stderr and "Traceback" not in r.stderr

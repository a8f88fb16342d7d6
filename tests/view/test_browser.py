"""The viewer in a real headless Chromium: a live sim with agent hosts over zenoh, and a recording.

Real processes on loopback (``aamcm sim``, ``aamcm agent``, ``aamcm view``), the page driven through its own
buttons. Skipped only when Debian's chromium is not installed at /usr/bin/chromium.
"""

from __future__ import annotations

import json
import os
import shutil
import time

from protocol import Frame, decode
from sim_server import launch
from sim_server.recording.reader import read_recording
from tests.integration.conftest import Harness
from tests.view.viewkit import chromium_page, dataset, need_chromium, small_recording, wait_serving


def _keep_screenshot(path) -> None:
    """Also copy the screenshot where ``AAMCM_VIEW_SCREENSHOTS`` says (how docs/figures/view_live.png is made)."""
    out = os.environ.get("AAMCM_VIEW_SCREENSHOTS")
    if out:
        os.makedirs(out, exist_ok=True)
        shutil.copy(path, os.path.join(out, path.name))


def _info(h: Harness) -> dict:
    r = h.cli("ctl", *h.ctl_args(), "info")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_live_sim_in_chromium(tmp_path) -> None:
    need_chromium()
    h = Harness(tmp_path)
    try:
        h.sim("--mode", "lockstep", "--task", "T5", "--fleet", "24", "--wait-hosts", "2", "--start-paused")
        h.agent("heuristic", "h1", aircraft="AC00*")
        h.agent("nominal", "h2", aircraft="AC01*")
        h.ready(hosts=["h1", "h2"])
        watch = h.watch()
        watch.watch_frames(keep=1000)
        vport = launch.free_port()
        view = h._start("view", launch.start, ["view", "--sim-id", h.sim_id, "--connect", launch.endpoint(h.port),
                                               "--port", str(vport)])
        url = wait_serving(view.p, view.log)
        with chromium_page(tmp_path / "profile") as (page, found):
            page.goto(url)
            page.wait_for_function("document.body.dataset.mode === 'live'", timeout=20_000)
            page.wait_for_function("!document.getElementById('live-controls').hidden")
            page.click("#btn-op")  # the sim starts held: OP runs it
            page.wait_for_function("Number(document.body.dataset.step) >= 150", timeout=60_000)
            page.click("#btn-hold")
            deadline = time.monotonic() + 20
            while True:
                info = _info(h)
                if info["paused"] or time.monotonic() > deadline:
                    break
                time.sleep(0.2)
            assert info["paused"] is True, "HOLD did not pause the sim"
            # held: no frame after the last one; the page must show exactly that frame
            n_frames = len(watch.frames)
            time.sleep(1.0)
            assert len(watch.frames) == n_frames, "frames still arrive after HOLD"
            last: Frame = watch.frames[-1]
            page.wait_for_function(f"document.body.dataset.step === '{last.step}'", timeout=10_000)
            page.wait_for_timeout(300)
            ds = dataset(page)
            assert int(ds["drawn"]) == len(last.acids) > 0, (ds, len(last.acids))
            assert ds["paused"] == "true"
            assert int(info["step"]) in (last.step, last.step + 1)
            # the hosts panel counts the owners of that frame
            owners = {o: (last.owners or []).count(o) for o in set(last.owners or [])}
            hosts = {row["host"]: row["aircraft"] for row in page.evaluate("window.aamcmView.hosts")}
            assert hosts == owners, (hosts, owners)
            # step 1 from the page: one more frame, drawn whole
            page.click("#btn-step")
            page.wait_for_function(f"document.body.dataset.step === '{last.step + 1}'", timeout=20_000)
            nxt = next(f for f in reversed(watch.frames) if f.step == last.step + 1)
            page.wait_for_timeout(200)
            assert int(dataset(page)["drawn"]) == len(nxt.acids)
            assert _info(h)["paused"] is True
            # click an aircraft of h1: its state and the actions applied to it
            acid = next(a for a, o in zip(nxt.acids, nxt.owners, strict=True) if o == "h1")
            xy = page.evaluate(f"""(() => {{ const S = window.aamcmView, c = document.getElementById('map');
                const i = S.frame.acid.indexOf('{acid}');
                return [c.clientWidth / 2 + (S.xy.x[i] - S.view.cx) * S.view.scale,
                        c.clientHeight / 2 - (S.xy.y[i] - S.view.cy) * S.view.scale]; }})()""")
            page.mouse.click(xy[0], xy[1])
            page.wait_for_function("document.body.dataset.selected", timeout=10_000)
            picked = dataset(page)["selected"]
            details = page.inner_text("#details")
            assert picked in nxt.acids and picked in details
            assert "last actions" in details and f"{nxt.step}:" in details
            page.wait_for_timeout(300)  # its route is drawn
            shot = tmp_path / "view_live.png"
            page.screenshot(path=str(shot))
            _keep_screenshot(shot)
            assert not found["errors"], found["errors"]
            assert not found["external"], f"the page asked the internet for {found['external']}"
    finally:
        h.close()
    assert "aamcm view: stopped" in view.output()  # SIGTERM: a clean stop, session closed


def test_recording_player_in_chromium(tmp_path) -> None:
    need_chromium()
    path = small_recording(tmp_path / "session.mcap")
    rec = read_recording(path)
    frames = [m for m in rec.messages if m.kind == "frame"]
    last = decode(frames[-1].payload, Frame)
    h = Harness(tmp_path)
    try:
        view = h._start("view", launch.start, ["view", str(path), "--port", str(launch.free_port()),
                                               "--speed", "1800"])
        url = wait_serving(view.p, view.log)
        with chromium_page(tmp_path / "profile") as (page, found):
            page.goto(url)
            page.wait_for_function("document.body.dataset.frameCount", timeout=20_000)
            assert int(dataset(page)["frameCount"]) == len(frames)
            page.click("#btn-play")
            page.wait_for_function("document.body.dataset.atEnd === 'true'", timeout=60_000)
            page.wait_for_function(f"document.body.dataset.step === '{last.step}'", timeout=10_000)
            ds = dataset(page)
            assert int(ds["frameIndex"]) == len(frames) - 1 and ds["playing"] == "false"
            assert int(ds["drawn"]) == len(last.acids)
            # the slider: jump back to the middle; the terminal counts are those recorded up to there
            mid = len(frames) // 2
            page.evaluate(f"(() => {{ const s = document.getElementById('slider'); s.value = {mid};"
                          "s.dispatchEvent(new Event('change')); })()")
            page.wait_for_function(f"document.body.dataset.frameIndex === '{mid}'", timeout=10_000)
            page.wait_for_timeout(300)
            want: dict[str, int] = {}
            for m in rec.messages[: frames[mid].index]:
                if m.kind == "events":
                    e = m.unpack()
                    if e.get("event") == "terminal":
                        want[e["data"]["state"]] = want.get(e["data"]["state"], 0) + 1
            assert page.evaluate("window.aamcmView.counts") == want
            mid_frame = decode(frames[mid].payload, Frame)
            assert int(dataset(page)["drawn"]) == len(mid_frame.acids)
            shot = tmp_path / "view_recording.png"
            page.screenshot(path=str(shot))
            _keep_screenshot(shot)
            assert not found["errors"], found["errors"]
            assert not found["external"], found["external"]
    finally:
        h.close()

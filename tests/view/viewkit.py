"""Shared by the viewer tests: a recording to play, the viewer as a process, and real headless Chromium."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlsplit

import pytest

CHROMIUM = "/usr/bin/chromium"
"""Debian's chromium (``apt-get install chromium``); the browser tests skip without it."""

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def need_chromium() -> None:
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM}: install Debian's (apt-get install chromium) to run the browser tests")


def small_recording(path: Path, *, task: str = "T5", fleet: int = 10, window_h: float = 0.25) -> Path:
    """A real MCAP recording of one short episode (the core through the server's frame builder, no zenoh)."""
    from sim_server.episode import build_config
    from sim_server.recording.synthetic import synthetic_episode
    from tests.recording.reckit import write

    cfg = build_config(task, placement="busiest", window_h=window_h, fleet=fleet)
    return write(path, synthetic_episode(cfg, seed=0, day=0))


def wait_serving(proc: subprocess.Popen, log: Path, timeout: float = 60.0) -> str:
    """The URL the ``aamcm view`` process prints once it serves."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = log.read_text() if log.exists() else ""
        for line in text.splitlines():
            if line.startswith("aamcm view: serving "):
                return line.split()[3]
        if proc.poll() is not None:
            raise AssertionError(f"aamcm view exited with {proc.returncode}: {text[-2000:]}")
        time.sleep(0.05)
    raise AssertionError(f"aamcm view did not serve within {timeout} s: {log.read_text()[-2000:]}")


@contextmanager
def chromium_page(profile: Path, *, width: int = 1300, height: int = 850) -> Iterator[tuple[object, dict]]:
    """A page in a fresh headless Chromium (empty profile in ``profile``). ``found["errors"]`` collects page
    errors, ``found["external"]`` any request to another host than 127.0.0.1 (aborted: the page must work
    offline)."""
    from playwright.sync_api import sync_playwright

    found: dict[str, list] = {"errors": [], "external": []}
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(str(profile), executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                   headless=True, viewport={"width": width, "height": height})
        try:
            def route(r) -> None:
                u = urlsplit(r.request.url)
                if u.scheme in ("data", "blob") or u.hostname == "127.0.0.1":
                    r.continue_()
                else:
                    found["external"].append(r.request.url)
                    r.abort()

            ctx.route("**/*", route)
            page = ctx.new_page()
            page.on("pageerror", lambda e: found["errors"].append(str(e)))
            yield page, found
        finally:
            ctx.close()


def dataset(page) -> dict[str, str]:
    return page.evaluate("Object.assign({}, document.body.dataset)")

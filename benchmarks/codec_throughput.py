"""Encode and decode times of the wire codec for the messages of one lockstep step at 100 aircraft.

The messages: a :class:`~protocol.Frame` of 100 aircraft (observations, routes of a few waypoints,
owners), the :class:`~protocol.ActionBatch` answering it (100 plain actions), one
:class:`~protocol.OwnshipState` and one :class:`~protocol.Action` (the per-aircraft keys), built from a
real simulation step (task T3, seed 0, after 300 steps). Decoding validates fully (``decode(payload,
expect, sim=...)``); encoding is the server's and the host's hot-path call (``check=False``) and the
checked one (``check=True``). Medians over ``--repeat`` rounds of ``--number`` calls; CPU time per call
[µs] (robust on a shared machine) and wall time. Prints one JSON line.

    python -m benchmarks.codec_throughput [--number 200] [--repeat 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from protocol import Action, ActionBatch, Frame, OwnshipState, decode, encode  # noqa: E402

SIM = "bench"


def step_messages(n: int = 100) -> dict:
    """The frame of a real step of ``n`` aircraft, its action batch, one state and one action."""
    from sim_server.core.scenario import load_scenario
    from sim_server.core.simulation import EpisodeSpec, Simulation
    from sim_server.episode import build_config
    from sim_server.frames import FrameBuilder, frame_states

    sim = Simulation(build_config("T3", fleet=2 * n), load_scenario("nyc"), [EpisodeSpec(0, 0)])
    for _ in range(300):
        sim.step()
    full, _ = FrameBuilder(sim).build()
    frame = Frame.from_states(full.step, full.t, frame_states(full, list(range(n))))  # exactly n rows
    frame.owners = ["h1" if i % 2 else "h2" for i in range(n)]
    frame.episode = 1
    actions = [Action(acid=a, step=frame.step, action=(i % 7) if i % 5 else None, host="h1", t=frame.t)
               for i, a in enumerate(frame.acids)]
    batch = ActionBatch(host="h1", step=frame.step, actions=actions, t=frame.t)
    state = frame_states(frame, [0])[0]
    return {"frame": frame, "actions": batch, "state": state, "action": actions[0]}


def _time(fn, number: int, repeat: int) -> dict:
    cpu, wall = [], []
    fn()
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(number):
            fn()
        cpu.append((time.process_time() - c0) / number * 1e6)
        wall.append((time.perf_counter() - w0) / number * 1e6)
    return {"cpu_us": round(statistics.median(cpu), 2), "wall_us": round(statistics.median(wall), 2)}


def measure(number: int = 200, repeat: int = 7) -> dict:
    msgs = step_messages()
    kinds = {"frame": Frame, "actions": ActionBatch, "state": OwnshipState, "action": Action}
    out: dict = {"aircraft_in_frame": len(msgs["frame"].acids)}
    for name, msg in msgs.items():
        payload = encode(msg, SIM)
        n = number * (10 if name in ("state", "action") else 1)
        out[name] = {
            "bytes": len(payload),
            "encode": _time(lambda msg=msg: encode(msg, SIM, check=False), n, repeat),
            "encode_checked": _time(lambda msg=msg: encode(msg, SIM), n, repeat),
            "decode": _time(lambda p=payload, k=kinds[name]: decode(p, k, sim=SIM), n, repeat),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    print(json.dumps(measure(args.number, args.repeat)))


if __name__ == "__main__":
    main()

"""Re-simulation check (docs/recording.md#what-verify-checks): feed a recording's seed, config and applied
actions to the core and confirm that it reproduces every recorded frame.

The recording is replayed **in file order** (the order the server published in):

- a ``reset`` event starts a segment: a fresh :class:`~sim_server.core.simulation.Simulation` built from
  the event's ``config`` (``SimConfig.from_dict``), ``scenario``, ``seed`` and ``day``;
- an ``applied`` batch (``ActionBatch(host="server")``) of step k is kept until the core leaves step k;
- a ``stack`` event of step k is run on the core (``sim.stack(command)``) when it is met, and its
  ``ok`` must match;
- any message stamped with a step beyond the core's advances the core, one ``step()`` per decision
  step, with the applied batch of that step (no batch recorded: no actions, and a warning);
- a ``frame`` of step k is compared with the frame the server's own builder
  (:class:`sim_server.frames.FrameBuilder`, one per episode as in the server) makes from the core at that
  point: aircraft ids and order, flight ids, positions, altitude, heading, speeds, energy, energy rate,
  P_c, the 128 observation features, types, vertiports, guidance modes and remaining routes — exactly
  (``tolerance`` 0) or within an absolute tolerance;
- an ``outcome`` of step k (published by the server after the step while someone subscribed) is compared
  with the outcome of the re-simulated step k (:func:`sim_server.frames.step_outcome`): aircraft, flight
  ids, rewards, the six reward terms, terminal states, final observations and ``done``;
- at the end of a segment every recorded ``terminal`` event must match the core's flight log (flight
  id and terminal state), and every flight the core ended before the last recorded sim time must have
  been recorded.

Recordings cut short are verified up to where they stop. A segment (an episode as recorded) that does not
end with the server's end-of-episode event or a reset by the same server — the file is truncated (a
recorder killed), the server was lost (its ``server`` presence record says ``alive: false``), a restarted
server began a new episode (another ``server_session`` in its reset data), or the recording simply
stopped — is *cut*: every recorded frame, outcome, stack command and terminal event is still checked, but
a terminal event is required only for flights that ended before the last ``applied`` batch of the segment
(the server publishes a step's terminal events before it applies the next step), and the result says where
each cut segment stops. No cut turns into "differs".

The first difference is reported with its step, aircraft and field. Frames recorded before the first
reset (a recorder started late) cannot be checked and are skipped with a warning. A recorder that missed
the reset event stores the reset data from the server's ``info`` reply (``aamcm.reset`` metadata with
``source: "info"``): such a recording verifies when it starts at step 0 of its episode, and is refused
(:class:`RecordingError`, "the recording starts at step K; verify needs the episode from its start")
when it starts later. A recording with no reset data at all cannot be verified (a
:class:`RecordingError`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from protocol.codec import decode
from protocol.messages import FEATURE_NAMES, REWARD_TERMS, ActionBatch, Event, Frame, Outcome
from protocol.validation import ProtocolError
from sim_server.core.errors import AamcmError

from . import layout
from .reader import RecordedMessage, Recording, read_recording
from .writer import RecordingError

NUMERIC_FIELDS = ("lat", "lon", "alt_m", "heading_deg", "tas_mps", "gs_mps", "energy_kwh", "energy_rate_kw",
                  "p_casualty")
STRING_FIELDS = ("flights", "types", "origins", "destinations", "targets", "modes")
FIELD_ORDER = NUMERIC_FIELDS + ("obs",) + STRING_FIELDS + ("route",)


@dataclass
class Mismatch:
    """The first place where the recording and the re-simulation disagree."""

    step: int
    t: float
    acid: str | None
    field: str
    recorded: Any
    expected: Any
    detail: str = ""
    segment: int = 0
    message: int = -1
    also: list[str] = field(default_factory=list)

    def line(self) -> str:
        who = f", aircraft {self.acid}" if self.acid else ""
        seg = f" (episode {self.segment})" if self.segment else ""
        text = (f"differs at step {self.step} (t = {self.t:.1f} s){seg}{who}: {self.field}: "
                f"recorded {_fmt(self.recorded)}, re-simulated {_fmt(self.expected)}")
        if self.detail:
            text += f" [{self.detail}]"
        if self.also:
            text += f"; also differs: {', '.join(self.also)}"
        return text


@dataclass
class VerifyResult:
    identical: bool
    mismatch: Mismatch | None = None
    segments: int = 0
    frames: int = 0
    states: int = 0
    steps: int = 0
    flights: int = 0
    stack_commands: int = 0
    outcomes: int = 0
    rewards: int = 0
    skipped_frames: int = 0
    complete_file: bool = True
    warnings: list[str] = field(default_factory=list)
    cuts: list[str] = field(default_factory=list)
    """Where each cut segment stops (one line each)."""

    def summary(self) -> str:
        s = (f"{self.frames} frames ({self.states} aircraft states) over {self.steps} steps in "
             f"{self.segments} episode(s), {self.flights} terminal states, {self.stack_commands} stack commands")
        if self.outcomes:
            s += f", {self.outcomes} step outcomes ({self.rewards} rewards)"
        if self.skipped_frames:
            s += f"; {self.skipped_frames} frames before the first reset not checked"
        if not self.complete_file:
            s += "; the file is truncated (checked up to its last complete chunk)"
        for c in self.cuts:
            s += f"; {c}"
        return s


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return repr(v)
    return str(v)


class _Stop(Exception):
    def __init__(self, mismatch: Mismatch) -> None:
        self.mismatch = mismatch


# ---------------------------------------------------------------------------------------------- frames


def compare_frame(recorded: Frame, expected: Frame, tolerance: float = 0.0) -> Mismatch | None:
    """The first difference between a recorded and an expected frame (same step), or None."""
    k, t = recorded.step, recorded.t
    if recorded.acids != expected.acids:
        extra = [a for a in recorded.acids if a not in set(expected.acids)]
        missing = [a for a in expected.acids if a not in set(recorded.acids)]
        if extra:
            return Mismatch(k, t, extra[0], "aircraft", "flying", "not flying",
                            f"{len(extra)} recorded aircraft not flying in the re-simulation")
        if missing:
            return Mismatch(k, t, missing[0], "aircraft", "absent", "flying",
                            f"{len(missing)} re-simulated aircraft absent from the recording")
        i = next(i for i, (a, b) in enumerate(zip(recorded.acids, expected.acids, strict=True)) if a != b)
        return Mismatch(k, t, recorded.acids[i], "aircraft order", recorded.acids[i], expected.acids[i],
                        f"row {i}")
    n = len(recorded.acids)
    if n == 0:
        return None
    bad: dict[str, np.ndarray] = {}
    for name in NUMERIC_FIELDS:
        a = np.asarray(getattr(recorded, name), dtype=np.float64)
        b = np.asarray(getattr(expected, name), dtype=np.float64)
        bad[name] = ~_close(a, b, tolerance)
    ro = np.asarray(recorded.obs, dtype=np.float32)
    eo = np.asarray(expected.obs, dtype=np.float32)
    obs_bad = ~_close(ro, eo, tolerance)
    bad["obs"] = obs_bad.any(axis=1)
    for name in STRING_FIELDS:
        a, b = getattr(recorded, name), getattr(expected, name)
        bad[name] = np.array([x != y for x, y in zip(a, b, strict=True)], dtype=bool)
    bad["route"] = _route_bad(recorded, expected, tolerance)
    rows = np.zeros(n, dtype=bool)
    for v in bad.values():
        rows |= v
    if not rows.any():
        return None
    i = int(np.flatnonzero(rows)[0])
    fields = [f for f in FIELD_ORDER if bad[f][i]]
    first = fields[0]
    acid = recorded.acids[i]
    if first == "obs":
        j = int(np.flatnonzero(obs_bad[i])[0])
        return Mismatch(k, t, acid, f"obs[{j}] {FEATURE_NAMES[j]}", float(ro[i, j]), float(eo[i, j]),
                        also=fields[1:])
    if first == "route":
        return Mismatch(k, t, acid, "route", recorded.route(i), expected.route(i), also=fields[1:])
    if first in NUMERIC_FIELDS:
        return Mismatch(k, t, acid, first, float(getattr(recorded, first)[i]), float(getattr(expected, first)[i]),
                        also=fields[1:])
    return Mismatch(k, t, acid, first, getattr(recorded, first)[i], getattr(expected, first)[i], also=fields[1:])


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    if tol <= 0:
        return a == b
    return np.abs(a - b) <= tol


def _route_bad(recorded: Frame, expected: Frame, tol: float) -> np.ndarray:
    n = len(recorded.acids)
    if recorded.route_len is None or expected.route_len is None:
        return np.zeros(n, dtype=bool)
    rl = np.asarray(recorded.route_len)
    el = np.asarray(expected.route_len)
    bad = rl != el
    rs = np.concatenate([[0], np.cumsum(rl)])
    es = np.concatenate([[0], np.cumsum(el)])
    for i in np.flatnonzero(~bad):
        a = recorded.route_latlon[rs[i]:rs[i + 1]]
        b = expected.route_latlon[es[i]:es[i + 1]]
        if not _close(np.asarray(a), np.asarray(b), tol).all():
            bad[i] = True
    return bad


def compare_outcome(recorded: Outcome, expected: Outcome, tolerance: float = 0.0) -> Mismatch | None:
    """The first difference between a recorded and a re-simulated step outcome (same step), or None."""
    k, t = recorded.step, recorded.t
    if recorded.acids != expected.acids:
        rs, es = set(recorded.acids), set(expected.acids)
        extra = [a for a in recorded.acids if a not in es]
        missing = [a for a in expected.acids if a not in rs]
        if extra:
            return Mismatch(k, t, extra[0], "outcome aircraft", "flew", "did not fly",
                            f"{len(extra)} aircraft of the recorded outcome did not fly in the re-simulation")
        if missing:
            return Mismatch(k, t, missing[0], "outcome aircraft", "absent", "flew",
                            f"{len(missing)} re-simulated aircraft absent from the recorded outcome")
        i = next(i for i, (a, b) in enumerate(zip(recorded.acids, expected.acids, strict=True)) if a != b)
        return Mismatch(k, t, recorded.acids[i], "outcome aircraft order", recorded.acids[i], expected.acids[i],
                        f"row {i}")
    for i, (a, b) in enumerate(zip(recorded.flights, expected.flights, strict=True)):
        if a != b:
            return Mismatch(k, t, recorded.acids[i], "outcome flight", a, b)
    for i, (a, b) in enumerate(zip(recorded.terminals, expected.terminals, strict=True)):
        if a != b:
            return Mismatch(k, t, recorded.acids[i], "outcome terminal", a or "(flying)", b or "(flying)")
    n = len(recorded.acids)
    if n:
        ra, ea = np.asarray(recorded.terms, dtype=np.float64), np.asarray(expected.terms, dtype=np.float64)
        bad = ~_close(ra, ea, tolerance)
        rb = ~_close(np.asarray(recorded.reward, dtype=np.float64), np.asarray(expected.reward, dtype=np.float64),
                     tolerance)
        rows = bad.any(axis=1) | rb
        if rows.any():
            i = int(np.flatnonzero(rows)[0])
            if rb[i]:
                return Mismatch(k, t, recorded.acids[i], "outcome reward", float(recorded.reward[i]),
                                float(expected.reward[i]))
            j = int(np.flatnonzero(bad[i])[0])
            return Mismatch(k, t, recorded.acids[i], f"outcome reward term {REWARD_TERMS[j]}", float(ra[i, j]),
                            float(ea[i, j]))
    ro = np.asarray(recorded.final_obs, dtype=np.float32)
    eo = np.asarray(expected.final_obs, dtype=np.float32)
    if ro.shape != eo.shape:  # cannot happen with equal terminals (the codec ties them), kept for safety
        return Mismatch(k, t, None, "outcome final_obs", ro.shape, eo.shape)
    ob = ~_close(ro, eo, tolerance)
    if ob.any():
        r, j = (int(x[0]) for x in np.nonzero(ob))
        i = recorded.ended()[r]
        return Mismatch(k, t, recorded.acids[i], f"outcome final_obs[{j}] {FEATURE_NAMES[j]}", float(ro[r, j]),
                        float(eo[r, j]))
    if bool(recorded.done) != bool(expected.done):
        return Mismatch(k, t, None, "outcome done", recorded.done, expected.done)
    return None


# ---------------------------------------------------------------------------------------------- segments


class _Segment:
    def __init__(self, index: int, data: dict[str, Any], message: RecordedMessage | None, scenarios: dict,
                 warnings: list[str], tolerance: float = 0.0) -> None:
        from sim_server import __version__
        from sim_server.core.config import SimConfig
        from sim_server.core.errors import ConfigError
        from sim_server.core.kernel import NUMERICS
        from sim_server.core.scenario import load_scenario
        from sim_server.core.simulation import EpisodeSpec, Simulation

        self.index = index
        where = f"reset {index}" + (f" (message {message.index})" if message else "")
        cfgd = data.get("config")
        if not isinstance(cfgd, dict):
            raise RecordingError(f"{where}: the reset data has no config; cannot re-simulate")
        try:
            cfg = SimConfig.from_dict(cfgd)
        except (ConfigError, TypeError, ValueError) as e:
            raise RecordingError(f"{where}: recorded config is not valid here: {e}") from None
        name = cfg.scenario
        if name not in scenarios:
            try:
                scenarios[name] = load_scenario(name)
            except (AamcmError, OSError, ValueError) as e:
                raise RecordingError(f"{where}: cannot load scenario {name!r}: {e}") from None
        seed, day = data.get("seed", 0), data.get("day", 0)
        if not isinstance(seed, int) or not isinstance(day, int):
            raise RecordingError(f"{where}: seed and day must be integers, got {seed!r}, {day!r}")
        ver = data.get("version")
        if ver is not None and ver != __version__:
            warnings.append(f"{where}: recorded with aamcm {ver}, re-simulated with {__version__}")
        numerics = data.get("numerics", 1)  # recordings before the compiled kernel carry none: the numpy core
        if numerics != NUMERICS:
            why = (f"{where}: recorded with aamcm {ver or '(unknown version)'}, whose core rounds differently "
                   f"(numerics {numerics}; this aamcm {__version__} has {NUMERICS}, docs/recording.md)")
            if tolerance == 0:
                raise RecordingError(f"{why}: verify it with aamcm {ver or 'of that version'}, or with --tolerance "
                                     f"1e-4 here")
            warnings.append(why)
        plugins = data.get("plugins")
        if plugins is not None and sorted(str(x).lower() for x in plugins) != sorted(x.lower() for x in cfg.plugins):
            warnings.append(f"{where}: plugins {plugins} differ from the config's {list(cfg.plugins)}")
        try:
            self.sim = Simulation(cfg, scenarios[name], [EpisodeSpec(seed, day)])
        except AamcmError as e:
            raise RecordingError(f"{where}: cannot build the simulation: {e}") from None
        from .synthetic import frame_builder

        self.builder = frame_builder(self.sim)
        self.outcomes: dict[int, Outcome] = {}  # re-simulated outcomes of the last steps, by step
        self.pending: dict[int, ActionBatch] = {}
        self.terminal: dict[str, tuple[str, int, float, str | None]] = {}
        self.t_max = 0.0
        self.t_applied = -1.0  # sim time of the last applied batch: terminal events up to it are all recorded
        self.k_applied = -1
        self.ended = False  # the server's end-of-episode event was recorded
        self.cut = ""  # why the segment is cut ("": not known to be)
        self.session = data.get("server_session")
        self.missing_batch_warned = False
        self.warnings = warnings
        self.steps = 0


class Verifier:
    """Streams a recording through the core (see the module doc). Use :func:`verify_recording`."""

    def __init__(self, tolerance: float = 0.0) -> None:
        self.tolerance = float(tolerance)
        self.with_outcomes = False
        self.result = VerifyResult(identical=True)
        self.seg: _Segment | None = None
        self.scenarios: dict = {}

    # -------------------------------------------------------------- driving
    def run(self, rec: Recording) -> VerifyResult:
        res = self.result
        res.complete_file = rec.complete
        if not rec.complete:
            res.warnings.append(f"recording is truncated: {rec.stop_reason}")
        self.with_outcomes = any(True for _ in rec.of_kind("outcome"))
        has_reset = any(_is_reset(m) for m in rec.of_kind("events"))
        late = [d for d in rec.meta(layout.META_RESET) if d.get("source") == layout.INFO_SOURCE]
        start = None
        if late:
            # the recorder joined after the reset event and stored the reset data from `info`: the messages
            # before the first recorded reset event (if any) belong to that episode
            k0 = _first_step(rec)
            if k0 is not None and k0 > 0:
                text = (f"{rec.path}: the recording starts at step {k0}; verify needs the episode from its start "
                        "(start the recorder before the sim, or while the sim waits for its agent hosts)")
                if not has_reset:
                    raise RecordingError(text)
                res.warnings.append(text + "; that first episode is not checked")
            elif k0 is not None:
                start = late[0]
        elif not has_reset:
            raise RecordingError(
                f"{rec.path}: no reset event recorded, so the run cannot be re-simulated (start the recorder "
                "before the sim, or record from the server with `aamcm sim --record FILE`)")
        try:
            if start is not None:
                self.seg = _Segment(0, dict(start), None, self.scenarios, res.warnings, self.tolerance)
                res.segments += 1
            for m in rec.messages:
                self._message(m)
            if self.seg is not None and not self.seg.ended and not self.seg.cut:
                self.seg.cut = ("the file is truncated" if not rec.complete
                                else "the recording stops before the episode ends")
            self._close_segment()
        except _Stop as s:
            res.identical = False
            res.mismatch = s.mismatch
        if res.identical and res.frames == 0:
            raise RecordingError(f"{rec.path}: no frames recorded after the reset; nothing to verify")
        return res

    def _message(self, m: RecordedMessage) -> None:
        if m.kind == "server" and self.seg is not None and not self.seg.ended:
            try:
                alive = m.unpack().get("alive")
            except Exception:
                alive = None
            if alive is False and not self.seg.cut:
                self.seg.cut = "the server was lost"
        if m.kind not in ("events", "frame", "applied", "outcome"):
            if self.seg is not None:
                self.seg.t_max = max(self.seg.t_max, m.sim_time_s)
            return
        try:
            msg = decode(m.payload)
        except ProtocolError as e:
            self.result.warnings.append(f"message {m.index} on {m.key} does not decode ({e}); skipped")
            return
        if isinstance(msg, Event) and msg.kind == "reset":
            prev = self.seg
            if prev is not None and not prev.ended and not prev.cut and prev.session != msg.data.get("server_session"):
                prev.cut = "a new server started"  # a restarted server: the old one's last step may be unrecorded
            self._close_segment()
            self.seg = _Segment(self.result.segments, dict(msg.data), m, self.scenarios, self.result.warnings,
                                 self.tolerance)
            self.result.segments += 1
            return
        seg = self.seg
        if seg is None:
            if isinstance(msg, Frame):
                self.result.skipped_frames += 1
            return
        seg.t_max = max(seg.t_max, m.sim_time_s, float(getattr(msg, "t", 0.0) or 0.0))
        if isinstance(msg, Frame):
            self._advance(msg.step, m)
            if seg.sim.k != msg.step:
                seg.warnings.append(f"frame of step {msg.step} (message {m.index}) arrived after step "
                                    f"{seg.sim.k}; not checked")
                return
            self._check_frame(msg, m)
        elif isinstance(msg, ActionBatch):
            self._advance(msg.step, m)
            seg.pending[msg.step] = msg
            if msg.t is not None:
                seg.t_applied = max(seg.t_applied, float(msg.t))
            seg.k_applied = max(seg.k_applied, msg.step)
        elif isinstance(msg, Outcome):
            self._advance(msg.step + 1, m)
            exp = seg.outcomes.pop(msg.step, None)
            if exp is None:
                seg.warnings.append(f"outcome of step {msg.step} (message {m.index}) arrived after step "
                                    f"{seg.sim.k}; not checked")
                return
            mm = compare_outcome(msg, exp, self.tolerance)
            self.result.outcomes += 1
            self.result.rewards += len(msg.acids)
            if mm is not None:
                mm.segment, mm.message = seg.index, m.index
                raise _Stop(mm)
        elif isinstance(msg, Event):
            if msg.kind == "info" and msg.data.get("what") in ("window_end", "stopped"):
                seg.ended = True  # the server flushed every event of the episode before this one
                seg.cut = ""
            elif msg.kind == "terminal":
                flight = str(msg.data.get("flight") or msg.acid)
                seg.terminal[flight] = (str(msg.data.get("state")), msg.step, msg.t, msg.acid)
            elif msg.kind == "stack":
                self._advance(msg.step, m)
                self._stack(msg, m)

    def _advance(self, k: int, m: RecordedMessage) -> None:
        from sim_server.core.errors import ActionError
        from sim_server.frames import before_step, step_outcome

        from .synthetic import core_actions

        seg = self.seg
        sim = seg.sim
        while sim.k < k:
            if sim.done.all():
                raise _Stop(Mismatch(k, m.sim_time_s, None, "episode", "running", "ended",
                                     f"the recording goes on to step {k} after the re-simulated window ended at "
                                     f"step {sim.k}", seg.index, m.index))
            batch = seg.pending.pop(sim.k, None)
            acts = rr = None
            if batch is None:
                if sim.state.active.any() and not seg.missing_batch_warned:
                    seg.warnings.append(f"episode {seg.index}: no applied batch recorded for step {sim.k} "
                                        "(and maybe later ones): assumed no actions")
                    seg.missing_batch_warned = True
            else:
                try:
                    acts, rr = core_actions(sim, batch)
                except KeyError as e:
                    raise _Stop(Mismatch(sim.k, sim.t, None, "applied", "batch", "invalid",
                                         f"applied batch of step {sim.k} does not fit the re-simulation: {e}",
                                         seg.index, m.index)) from None
            before = before_step(sim, seg.builder) if self.with_outcomes else None
            try:
                res = sim.step(acts, rr)
            except ActionError as e:
                raise _Stop(Mismatch(sim.k, sim.t, None, "applied", "batch", "rejected by the core", str(e),
                                     seg.index, m.index)) from None
            if before is not None:
                seg.outcomes[sim.k - 1] = step_outcome(sim, res, before)
                for old in [j for j in seg.outcomes if j < sim.k - 4]:
                    del seg.outcomes[old]
            seg.steps += 1
            self.result.steps += 1

    def _check_frame(self, f: Frame, m: RecordedMessage) -> None:
        seg = self.seg
        if (f.route_len is not None) != seg.builder.routes:
            from .synthetic import frame_builder

            seg.builder = frame_builder(seg.sim, routes=f.route_len is not None)
        exp, _ = seg.builder.build()
        mm = compare_frame(f, exp, self.tolerance)
        self.result.frames += 1
        self.result.states += len(f.acids)
        if mm is not None:
            mm.segment, mm.message = seg.index, m.index
            raise _Stop(mm)

    def _stack(self, e: Event, m: RecordedMessage) -> None:
        seg = self.seg
        cmd = e.data.get("command")
        if not isinstance(cmd, str):
            seg.warnings.append(f"stack event (message {m.index}) without a command; skipped")
            return
        word = cmd.strip().split()[0].upper() if cmd.strip() else ""
        if word == "RESET":
            self._close_segment(keep=True)
        r = seg.sim.stack(cmd)
        if r.ok:
            seg.sim.invalidate_observation()  # as the server does: the next observation sees the command's effect
        self.result.stack_commands += 1
        rec_ok = e.data.get("ok")
        if isinstance(rec_ok, bool) and rec_ok != r.ok:
            raise _Stop(Mismatch(e.step, e.t, None, f"stack {cmd!r}", f"ok={rec_ok}", f"ok={r.ok}", r.message,
                                 seg.index, m.index))

    def _close_segment(self, keep: bool = False) -> None:
        from sim_server.core.metrics import flight_records

        seg = self.seg
        if seg is None:
            return
        # the last recorded step may still have its batch pending; take it when the recording shows its outcome
        sim = seg.sim
        while seg.pending and not sim.done.all():
            k = min(seg.pending)
            if k < sim.k:
                seg.pending.pop(k)
                continue
            if sim.t + sim.config.decision_dt_s > seg.t_max + 1e-6:
                break
            self._advance(sim.k + 1, _Fake(seg.t_max))
        records = {r["flight"]: r for r in flight_records(sim) if r["episode"] == 0}
        problems: list[Mismatch] = []
        for flight, (state, k, t, acid) in seg.terminal.items():
            r = records.get(flight)
            if r is None:
                problems.append(Mismatch(k, t, acid, "terminal", state, "still flying or absent",
                                         f"flight {flight}", seg.index))
            elif r["terminal"] != state:
                problems.append(Mismatch(k, t, acid, "terminal", state, r["terminal"], f"flight {flight}", seg.index))
        # a cut segment may lack the terminal events of its last step: only those before its last applied batch
        t_sure = seg.t_applied if seg.cut else seg.t_max
        for flight, r in records.items():
            if flight not in seg.terminal and r["t_end_s"] <= t_sure + 1e-6:
                problems.append(Mismatch(-1, r["t_end_s"], r["aircraft"], "terminal", "not recorded",
                                         r["terminal"], f"flight {flight}", seg.index))
        self.result.flights += len(seg.terminal)
        if seg.cut and not problems:
            self.result.cuts.append(f"episode {seg.index} checked up to step {sim.k} (t = {sim.t:.0f} s), where "
                                    f"its recording stops: {seg.cut}")
        if problems:
            problems.sort(key=lambda p: p.t)
            p = problems[0]
            if p.step < 0:
                p.step = int(round(p.t / sim.config.decision_dt_s))
            raise _Stop(p)
        if keep:
            seg.terminal = {}
            seg.pending = {}
        else:
            self.seg = None


class _Fake:
    def __init__(self, t: float) -> None:
        self.sim_time_s = t
        self.index = -1


def _first_step(rec: Recording) -> int | None:
    """The step of the first frame, applied batch or outcome before the first reset event (None: none)."""
    for m in rec.messages:
        if m.kind == "events" and _is_reset(m):
            return None
        if m.kind in ("frame", "applied", "outcome"):
            try:
                body = m.unpack()
            except Exception:
                continue
            if isinstance(body, dict) and type(body.get("step")) is int:
                return int(body["step"])
    return None


def _is_reset(m: RecordedMessage) -> bool:
    try:
        body = m.unpack()
    except Exception:
        return False
    return isinstance(body, dict) and body.get("event") == "reset"


def verify_recording(source: str | Path | Recording, *, tolerance: float = 0.0) -> VerifyResult:
    """Verify a recording (a path or a :class:`Recording`); see the module doc. Raises
    :class:`RecordingError` when it cannot be verified at all."""
    rec = source if isinstance(source, Recording) else read_recording(source)
    return Verifier(tolerance).run(rec)

"""``Recorder``: write wire samples into a chunked MCAP file (docs/recording.md#making-a-recording).

    rec = Recorder("out/session.mcap", metadata={"config": cfg.to_dict(), "seed": 0, ...})
    rec.write(key, payload, sim_time_s, wall_time_ns)      # every sample, any thread
    rec.close()                                            # summary, footer: a complete file

The file is opened (and the free disk space checked) in the constructor, so a bad path or a full disk
fails before anything subscribes. Chunks are small (256 KiB by default) and flushed at least every
``flush_interval_s`` of wall time, so a recorder killed with SIGKILL leaves a file that
:func:`~sim_server.recording.reader.read_recording` reads up to its last complete chunk.
"""

from __future__ import annotations

import errno
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
from mcap.writer import CompressionType, Writer

from sim_server.core.errors import AamcmError

from . import layout

DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk: what a SIGKILL can lose at most (with ``flush_interval_s`` of time)."""

DEFAULT_MIN_FREE_BYTES = 64 * 1024 * 1024
"""Refuse to start recording with less free space than this on the target file system."""

DEFAULT_FLUSH_INTERVAL_S = 1.0


class RecordingError(AamcmError):
    """A recording cannot be written or read (bad path, full disk, not an MCAP file...): exit status 2."""


def _software_version() -> str:
    try:
        from sim_server import __version__

        return __version__
    except ImportError:  # pragma: no cover
        return "unknown"


def check_writable(path: str | os.PathLike, min_free_bytes: int = DEFAULT_MIN_FREE_BYTES) -> Path:
    """Raise :class:`RecordingError` unless ``path`` can be created and its disk has room; return it.

    Creates the parent folder if needed. Does not create the file.
    """
    p = Path(path)
    if p.exists() and p.is_dir():
        raise RecordingError(f"cannot record to {p}: it is a directory")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RecordingError(f"cannot record to {p}: cannot create folder {p.parent}: {e.strerror or e}") from None
    try:
        free = shutil.disk_usage(p.parent).free
    except OSError as e:
        raise RecordingError(f"cannot record to {p}: {e.strerror or e}") from None
    if free < min_free_bytes:
        raise RecordingError(
            f"cannot record to {p}: only {free / 2**20:.1f} MiB free on its disk "
            f"(need at least {min_free_bytes / 2**20:.0f} MiB)"
        )
    return p


class Recorder:
    """Writes samples of one sim's key space to an MCAP file. Thread-safe; ``close()`` is idempotent.

    ``metadata``: the run's description (``config`` as ``SimConfig.to_dict()``, ``seed``, ``day``,
    ``task``, ``scenario``, ``plugins``, ``version``, anything else) written as the ``aamcm.run``
    metadata record. Every ``reset`` event written is also stored as an ``aamcm.reset`` record
    (``reset_metadata=True``). ``prefix``: the key prefix of the sim's keys.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        metadata: dict[str, Any] | None = None,
        sim: str | None = None,
        prefix: str = "aamcm",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        min_free_bytes: int = DEFAULT_MIN_FREE_BYTES,
        compression: str = "zstd",
        reset_metadata: bool = True,
        writer_name: str = "aamcm",
    ) -> None:
        self.path = check_writable(path, min_free_bytes)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise RecordingError(f"cannot record to {self.path}: {e.strerror or e}") from None
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            self._file.close()
            raise RecordingError(f"unknown compression {compression!r}; use zstd, lz4 or none")
        self.prefix = prefix
        self.flush_interval_s = float(flush_interval_s)
        self.reset_metadata = reset_metadata
        self._lock = threading.Lock()
        self._closed = False
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[str, int] = {}
        self._last_t = 0.0
        self._n_resets = 0
        self.messages = 0
        self.sim_samples = 0  # messages that came from the wire (not the recorder's presence records)
        self.bytes_in = 0
        self.sim: str | None = sim
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp[compression],
                              enable_data_crcs=True)
        try:
            self._writer.start(profile="", library=f"{writer_name} {_software_version()} (mcap-python)")
            self._add_metadata(layout.META_RECORDING, {
                "format": layout.FORMAT,
                "schema_version": _schema_version(),
                "software_version": _software_version(),
                "writer": writer_name,
                "prefix": prefix,
                "sim": sim,
                "started_wall_ns": time.time_ns(),
            })
            if metadata:
                self._add_metadata(layout.META_RUN, metadata)
            self._file.flush()
        except OSError as e:
            self._abort()
            raise RecordingError(f"cannot record to {self.path}: {e.strerror or e}") from None
        self._last_flush = time.monotonic()

    # ------------------------------------------------------------------ writing
    def write(self, key: str, payload: bytes, sim_time_s: float | None = None,
              wall_time_ns: int | float | None = None, *, _presence: bool = False) -> None:
        """Record one sample published on ``key``.

        ``sim_time_s``: sim time [s] of the sample (the MCAP log time); None: the payload's ``t``, else the
        last sim time seen. ``wall_time_ns``: wall-clock time of publication or reception (the MCAP
        publish time) as int nanoseconds since the epoch — a float is taken as seconds
        (``time.time()``); None: now.
        """
        if isinstance(payload, (bytearray, memoryview)):
            payload = bytes(payload)
        if wall_time_ns is None:
            wall = time.time_ns()
        elif isinstance(wall_time_ns, float):
            wall = int(round(wall_time_ns * 1e9))
        else:
            wall = int(wall_time_ns)
        spec = layout.channel_for_key(key, self.prefix)
        body = None
        if spec.ident_field or spec.kind == "events" or sim_time_s is None:
            body = _unpack(payload)
        if spec.ident_field:
            if layout.idents_of(body, spec.ident_field) != spec.ident:  # the payload does not name its key's ids
                spec = layout.ChannelSpec("raw", key)
        if spec.kind == "raw" and body is None:
            body = _unpack(payload)
        if sim_time_s is None:
            t = body.get("t") if isinstance(body, dict) else None
            sim_time_s = float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) else None
        with self._lock:
            if self._closed:
                raise RecordingError(f"recording {self.path} is closed")
            if sim_time_s is None or sim_time_s != sim_time_s:  # None or NaN
                sim_time_s = self._last_t
            else:
                self._last_t = float(sim_time_s)
            if self.sim is None and isinstance(body, dict) and isinstance(body.get("sim"), str):
                self.sim = body["sim"]
            try:
                cid = self._channel(spec, payload_is_msgpack=body is not None or spec.kind != "raw")
                self._writer.add_message(cid, log_time=max(0, int(round(sim_time_s * 1e9))), data=payload,
                                         publish_time=wall, sequence=self.messages & 0xFFFFFFFF)
                self.messages += 1
                self.sim_samples += not _presence
                self.bytes_in += len(payload)
                if (spec.kind == "events" and self.reset_metadata and isinstance(body, dict)
                        and body.get("event") == "reset"):
                    self._write_reset(body)
                self._maybe_flush()
            except OSError as e:
                raise RecordingError(_os_reason(self.path, e)) from None

    def write_presence(self, key: str, alive: bool, wall_time_ns: int | None = None) -> None:
        """Record a liveliness token of ``key`` appearing (``alive``) or disappearing."""
        payload = msgpack.packb({"v": _schema_version(), "sim": self.sim or "", "kind": layout.PRESENCE_KIND,
                                 "key": key, "alive": bool(alive), "t": self._last_t}, use_bin_type=True)
        self.write(key, payload, self._last_t, wall_time_ns, _presence=True)

    def add_metadata(self, name: str, data: dict[str, Any]) -> None:
        """Write a metadata record now (values JSON-encoded)."""
        with self._lock:
            if self._closed:
                raise RecordingError(f"recording {self.path} is closed")
            try:
                self._add_metadata(name, data)
                self._file.flush()
            except OSError as e:
                raise RecordingError(_os_reason(self.path, e)) from None

    @property
    def resets_written(self) -> int:
        """``aamcm.reset`` records written so far (reset events seen, or reset data taken from ``info``)."""
        return self._n_resets

    def add_reset_from_info(self, info: dict[str, Any], *, step: int | None = None, t: float | None = None) -> None:
        """Write an ``aamcm.reset`` record from a server's ``info`` reply (for a recorder that joined after
        the reset event): the reset fields, ``source: "info"`` and the ``step`` / ``t`` the sim was at."""
        meta = {k: info[k] for k in layout.RESET_INFO_FIELDS if k in info}
        with self._lock:
            if self._closed:
                raise RecordingError(f"recording {self.path} is closed")
            meta.update({"source": layout.INFO_SOURCE, "index": self._n_resets, "sim": info.get("sim", self.sim),
                         "step": step if step is not None else info.get("step"),
                         "t": t if t is not None else info.get("t"), "message": self.messages})
            self._n_resets += 1
            try:
                self._add_metadata(layout.META_RESET, meta)
                self._flush_now()
                self._file.flush()
            except OSError as e:
                raise RecordingError(_os_reason(self.path, e)) from None

    def flush(self) -> None:
        """Close the chunk in progress and push everything to the OS (survives a SIGKILL)."""
        with self._lock:
            if not self._closed:
                self._flush_now()

    def maybe_flush(self) -> None:
        """:meth:`flush` if the last flush is older than ``flush_interval_s`` (call it when idle)."""
        with self._lock:
            if not self._closed and self.messages and time.monotonic() - self._last_flush >= self.flush_interval_s:
                self._flush_now()

    def close(self) -> None:
        """Finish the file (summary, footer, magic) and close it. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            except OSError as e:
                raise RecordingError(_os_reason(self.path, e)) from None
            finally:
                self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _abort(self) -> None:
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass

    def _add_metadata(self, name: str, data: dict[str, Any]) -> None:
        self._writer.add_metadata(name, layout.meta_strings(data))

    def _write_reset(self, body: dict) -> None:
        data = body.get("data") if isinstance(body.get("data"), dict) else {}
        meta = {k: data[k] for k in data}
        meta.update({"index": self._n_resets, "sim": body.get("sim"), "step": body.get("step"), "t": body.get("t"),
                     "message": self.messages - 1})
        self._n_resets += 1
        self._add_metadata(layout.META_RESET, meta)
        self._flush_now()

    def _channel(self, spec: layout.ChannelSpec, payload_is_msgpack: bool) -> int:
        ck = (spec.kind, spec.topic)
        cid = self._channels.get(ck)
        if cid is not None:
            return cid
        if spec.kind == "raw":
            sid = 0
            enc = layout.MESSAGE_ENCODING if payload_is_msgpack else layout.RAW_ENCODING
        else:
            name = layout.KIND_SCHEMA.get(spec.kind, "")
            sid = self._schemas.get(name, 0)
            if name and not sid:
                sid = self._writer.register_schema(f"aamcm.{name}", layout.SCHEMA_ENCODING, layout.schema_json(name))
                self._schemas[name] = sid
            enc = layout.MESSAGE_ENCODING
        meta = {"kind": spec.kind, "ident_field": spec.ident_field}
        cid = self._writer.register_channel(spec.topic, enc, sid, meta)
        self._channels[ck] = cid
        return cid

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self._flush_now()

    def _flush_now(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()


def _schema_version() -> int:
    from protocol.messages import SCHEMA_VERSION

    return SCHEMA_VERSION


def _unpack(payload: bytes) -> Any:
    try:
        return msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # garbage is recorded as it came, on a raw channel
        return None


def _os_reason(path: Path, e: OSError) -> str:
    if e.errno == errno.ENOSPC:
        return f"recording {path}: the disk is full"
    return f"recording {path}: {e.strerror or e}"

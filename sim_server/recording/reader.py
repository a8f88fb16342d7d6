"""``read_recording(path)``: every message of an aamcm MCAP file, in file (arrival) order.

Reads sequentially with the ``mcap`` library's stream reader (chunk CRCs and the data-section CRC
checked), so it needs no summary section: a file cut short — a recorder killed with SIGKILL, a disk
that filled up — reads up to its last complete chunk, and the result says where and why it stopped
(``complete`` False, ``stop_reason``). A file that is not MCAP at all raises :class:`RecordingError`.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from . import layout
from .writer import RecordingError

_MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    kind: str
    ident_field: str
    message_encoding: str
    schema: str


@dataclass
class RecordedMessage:
    """One recorded sample. ``key``: the exact key it was published on; ``kind``: its channel kind
    (``frame``, ``events``, ``applied``, ...); times in ns (log = sim time, publish = wall time)."""

    index: int
    key: str
    kind: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int
    channel_id: int

    @property
    def sim_time_s(self) -> float:
        return self.log_time_ns / 1e9

    def decode(self) -> Any:
        """The protocol message (strict :func:`protocol.codec.decode`); raises ProtocolError."""
        from protocol.codec import decode

        return decode(self.payload)

    def unpack(self) -> Any:
        """The raw msgpack value (no validation)."""
        return msgpack.unpackb(self.payload, raw=False, strict_map_key=False)


@dataclass(frozen=True)
class ChunkInfo:
    offset: int
    length: int
    messages: int


@dataclass
class Recording:
    """What :func:`read_recording` found. ``complete``: footer reached and every CRC good."""

    path: Path
    messages: list[RecordedMessage] = field(default_factory=list)
    metadata: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    chunks: list[ChunkInfo] = field(default_factory=list)
    library: str = ""
    complete: bool = False
    stop_reason: str | None = None
    bytes_read: int = 0
    file_size: int = 0

    @property
    def truncated(self) -> bool:
        return not self.complete

    def of_kind(self, *kinds: str) -> Iterator[RecordedMessage]:
        return (m for m in self.messages if m.kind in kinds)

    def meta(self, name: str) -> list[dict[str, Any]]:
        """Every metadata record called ``name``, values decoded."""
        return [d for n, d in self.metadata if n == name]

    def resets(self) -> list[dict[str, Any]]:
        """The reset data of every reset, in order: from the ``events`` channel when recorded there,
        else from the ``aamcm.reset`` / ``aamcm.run`` metadata."""
        out = []
        for m in self.of_kind("events"):
            try:
                body = m.unpack()
            except Exception:
                continue
            if isinstance(body, dict) and body.get("event") == "reset":
                d = dict(body.get("data") or {})
                d.setdefault("sim", body.get("sim"))
                d["_message"] = m.index
                out.append(d)
        if out:
            return out
        out = [dict(d) for d in self.meta(layout.META_RESET)]
        if not out:
            out = [dict(d) for d in self.meta(layout.META_RUN)]
        return out

    def summary_line(self) -> str:
        kinds: dict[str, int] = {}
        for m in self.messages:
            kinds[m.kind] = kinds.get(m.kind, 0) + 1
        state = "complete" if self.complete else f"TRUNCATED ({self.stop_reason})"
        parts = ", ".join(f"{k} {n}" for k, n in sorted(kinds.items()))
        return f"{self.path}: {len(self.messages)} messages ({parts}); {len(self.chunks)} chunks; {state}"


class _CountingFile:
    """A file wrapper that counts the bytes consumed: the reader's position, for chunk offsets."""

    def __init__(self, f) -> None:
        self._f = f
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        b = self._f.read(n)
        self.pos += len(b)
        return b


def read_recording(path: str | os.PathLike, *, validate_crcs: bool = True) -> Recording:
    """Read every message of the recording at ``path`` (see the module doc). Raises
    :class:`RecordingError` if the file does not exist or is not an MCAP file."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if p.is_dir():
        raise RecordingError(f"{p}: is a directory, not a recording")
    size = p.stat().st_size
    rec = Recording(path=p, file_size=size)
    with open(p, "rb") as raw:
        head = raw.read(MAGIC_SIZE)
        if head != _MAGIC:
            raise RecordingError(f"{p}: not an MCAP file (bad magic bytes)")
        raw.seek(0)
        f = _CountingFile(raw)
        reader = StreamReader(f, emit_chunks=True, validate_crcs=validate_crcs, record_size_limit=max(size, 1))
        schemas: dict[int, Schema] = {}
        pending: list[tuple[int, Message]] = []
        try:
            for record in reader.records:
                start = rec.bytes_read
                rec.bytes_read = f.pos
                if isinstance(record, Header):
                    rec.library = record.library
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    _add_channel(rec, record, schemas)
                elif isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=validate_crcs)
                    n = 0
                    for r in inner:
                        if isinstance(r, Schema):
                            schemas[r.id] = r
                        elif isinstance(r, Channel):
                            _add_channel(rec, r, schemas)
                        elif isinstance(r, Message):
                            pending.append((start, r))
                            n += 1
                    _take(rec, pending)
                    rec.chunks.append(ChunkInfo(start, f.pos - start, n))
                elif isinstance(record, Message):
                    pending.append((start, record))
                    _take(rec, pending)
                elif isinstance(record, Metadata):
                    rec.metadata.append((record.name, layout.meta_values(record.metadata)))
                elif isinstance(record, DataEnd):
                    pass
                elif isinstance(record, Footer):
                    rec.complete = True
        except (McapError, struct.error, ValueError, EOFError, RuntimeError, zlib.error, UnicodeDecodeError) as e:
            rec.complete = False
            rec.stop_reason = _reason(e, rec, size)
        except Exception as e:  # zstandard.ZstdError and other decompressor errors
            rec.complete = False
            rec.stop_reason = _reason(e, rec, size)
        else:
            if not rec.complete:
                rec.stop_reason = "no footer: the file ends early"
    head = rec.meta(layout.META_RECORDING)
    v = head[0].get("schema_version") if head else None
    if isinstance(v, int) and v not in layout.READS_SCHEMA_VERSIONS:
        raise RecordingError(f"{p}: recorded with wire schema version {v}; this aamcm reads version "
                             f"{', '.join(map(str, layout.READS_SCHEMA_VERSIONS))} (docs/protocol.md, schema version "
                             "policy): read it with the aamcm release that wrote it")
    return rec


def _reason(e: Exception, rec: Recording, size: int) -> str:
    name = type(e).__name__
    text = str(e) or name
    where = f"after {rec.bytes_read} of {size} bytes"
    if name == "EndOfFile" or isinstance(e, (struct.error, EOFError)):
        return f"file ends inside a record {where} (truncated: last complete chunk kept)"
    if "crc" in text.lower():
        return f"CRC mismatch {where} ({text}); data after it ignored"
    return f"unreadable record {where} ({name}: {text}); data after it ignored"


def _add_channel(rec: Recording, ch: Channel, schemas: dict[int, Schema]) -> None:
    sname = schemas[ch.schema_id].name if ch.schema_id in schemas else ""
    rec.channels[ch.id] = ChannelInfo(
        id=ch.id,
        topic=ch.topic,
        kind=ch.metadata.get("kind", "raw"),
        ident_field=ch.metadata.get("ident_field", ""),
        message_encoding=ch.message_encoding,
        schema=sname,
    )


def _take(rec: Recording, pending: list[tuple[int, Message]]) -> None:
    for _, m in pending:
        ch = rec.channels.get(m.channel_id)
        if ch is None:
            raise RecordingError(f"{rec.path}: message on unknown channel {m.channel_id}")
        key = ch.topic
        if ch.ident_field:
            try:
                ids = layout.idents_of(msgpack.unpackb(m.data, raw=False, strict_map_key=False), ch.ident_field)
            except Exception:
                ids = None
            key = layout.key_from_topic(ch.topic, *ids) if ids is not None else ch.topic
        rec.messages.append(RecordedMessage(len(rec.messages), key, ch.kind, m.data, m.log_time, m.publish_time,
                                            m.channel_id))
    pending.clear()

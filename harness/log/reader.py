"""Reading run logs back: :func:`read_log`, :func:`read_summary`, and :func:`recover`.

``read_log`` trusts nothing it has not checked. Before parsing it checks, over the whole file:
the MCAP magic at both ends, the footer, the summary CRC (footer) and the data-section CRC
(DataEnd), which together cover every byte; then each chunk's size and CRC; then the
summary's statistics (per-channel message counts, chunk, metadata, attachment counts, time
range) and chunk/metadata/attachment indexes against what the data section holds; then each
message's JSON, keys and widths, and ``log_time == round(t * 1e9)``. Any damage (truncation,
bit flips, not an MCAP, garbage JSON, a missing channel) is a :class:`~el_harness.errors.LogError`
naming the file and, where known, the offset, record, channel and message; never a short
read.

Records are parsed with ``mcap.records`` (``mcap`` 1.6.0); messages inside a chunk are split
by a local loop instead of ``mcap.reader``'s, which builds a record object and makes some
ten calls per message: a long log has 10⁵ messages and more (docs/performance.md). ``recover``
walks the records linearly like ``mcap``'s ``StreamReader`` and rewrites what survived with
``mcap.writer.Writer``.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import os
import pathlib
import struct
import zlib
from collections.abc import Iterable

import numpy as np
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, Header,
                          Metadata, MetadataIndex, Schema, Statistics)

from el_harness.errors import InputError, LogError
from el_harness.inputs import short
from el_harness.status import SALVAGED
from el_harness.log.format import (DATA_END_SIZE, EVENT_SCHEMA_NAME, EVENTS_TOPIC, FOOTER_SIZE, MAGIC,
                               MESSAGE_ENCODING, MSG_HEADER, REC_HEADER, SCHEMA_ENCODING,
                               ChannelFormat, FormatError, attachment_crc_ok, chunk_data,
                               decode_event, decode_metadata, encode_metadata, fields_from_schema, iter_records,
                               open_mcap_writer, opname, parse)

_SUMMARY_OPCODES = {Opcode.FOOTER, Opcode.DATA_END, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                    Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET, Opcode.HEADER}
_MIN_SIZE = 8 + 9 + DATA_END_SIZE + FOOTER_SIZE + 8
_SAFETY_NET = (struct.error, ValueError, KeyError, IndexError, TypeError, OverflowError,
               UnicodeDecodeError, RecursionError, zlib.error, AttributeError)


@dataclasses.dataclass
class LogData:
    """A run log read back by :func:`read_log`.

    Attributes:
        channels: topic -> ``{"t": (n,), field: (n, width)}`` float64 arrays, bit-exact (NaN
            where NaN was written); only the topics asked for.
        events: the ``/events`` messages in file order, as dicts (``t``, ``timestamp``,
            ``level``, ``name``, ``message``, ``file``, ``line``).
        metadata: record name -> record, non-string values JSON-decoded back.
        attachments: name -> bytes.
        message_counts: topic -> messages in the file (every channel, ``/events`` too).
        fields: topic -> field widths, for every data channel in the file.
        path: the file read.
    """

    channels: dict[str, dict[str, np.ndarray]]
    events: list[dict]
    metadata: dict[str, dict]
    attachments: dict[str, bytes]
    message_counts: dict[str, int]
    fields: dict[str, dict[str, int]] = dataclasses.field(default_factory=dict)
    path: pathlib.Path | None = None


def read_log(path, *, channels: Iterable[str] | None = None) -> LogData:
    """Reads a finished run log, checking every byte (see the module docstring).

    Args:
        path: an ``.mcap`` written by :class:`~el_harness.log.writer.RunLogWriter` (or by
            :func:`recover`).
        channels: topics to decode (default: all); each must exist. Events are always read.

    Returns:
        The arrays, events, metadata, attachments and per-topic message counts.

    Raises:
        LogError: anything wrong with the file, with what and where.
    """
    path = pathlib.Path(path)
    if isinstance(channels, str):
        channels = [channels]
    wanted = None if channels is None else set(channels)
    buf = _read_bytes(path)
    try:
        return _read_log(path, buf, wanted)
    except FormatError as e:
        raise LogError(_where(path, e)) from None
    except _SAFETY_NET as e:  # a check this reader lacks; still one line, still a LogError
        raise LogError(f"{path}: unreadable log ({type(e).__name__}: {e})") from None


def read_summary(path) -> dict:
    """What a finished log holds, from its summary section and metadata records only.

    Reads the header, the footer, the summary section (CRC-checked; ~100 bytes per chunk) and
    each metadata record through the metadata index; no chunk is read, so its cost does not
    grow with the log's data (``bench/log_bench.py``). Damage inside chunks goes unnoticed here (use
    :func:`read_log`), and metadata records, which MCAP gives no CRC of their own, are only
    checked for structure: the data-section CRC that covers them needs the whole file.

    Returns:
        ``{"path", "library", "profile", "message_count", "chunk_count",
        "start_time", "end_time"`` (first and last log_time, s of sim time; None without
        messages), ``"channels": {topic: {"messages", "schema", "fields"}}`` (``fields``:
        widths, None for ``/events``), ``"metadata": {name: record}``,
        ``"attachments": {name: {"media_type", "size", "log_time"}}}``.

    Raises:
        LogError: not an MCAP, unfinished or truncated (no footer), or a damaged summary.
    """
    path = pathlib.Path(path)
    try:
        with open(path, "rb") as f:
            size = f.seek(0, os.SEEK_END)
            f.seek(0)
            head = f.read(min(size, 1 << 16))
            _check_ends(path, head, size, f)
            f.seek(size - 8 - FOOTER_SIZE)
            tail = f.read(FOOTER_SIZE)
            summary_start, footer_off = _footer(path, tail, size)
            f.seek(summary_start)
            summary_bytes = f.read(footer_off + 25 - summary_start)
            _check_summary_crc(path, summary_bytes, tail)
            summary = _parse_summary(summary_bytes, summary_start, footer_off - summary_start,
                                     parse_chunk_indexes=False)
            header = _parse_header(head)
            metadata = {}
            for index in summary.metadata_indexes:
                f.seek(index.offset)
                rec = f.read(index.length)
                md = _parse_indexed(rec, index.offset, Opcode.METADATA, Metadata)
                if md.name != index.name:
                    raise FormatError(index.offset, f"metadata record is {md.name!r}, its index says {index.name!r}")
                metadata[md.name] = decode_metadata(md.metadata)
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None
    except FormatError as e:
        raise LogError(_where(path, e)) from None
    except _SAFETY_NET as e:
        raise LogError(f"{path}: unreadable summary ({type(e).__name__}: {e})") from None
    stats = summary.statistics
    if stats is None:
        raise LogError(f"{path}: the summary has no statistics record")
    counts = stats.channel_message_counts
    if (sum(counts.values()) != stats.message_count or stats.chunk_count != summary.chunk_count
            or stats.metadata_count != len(summary.metadata_indexes)
            or stats.attachment_count != len(summary.attachment_indexes)):
        raise LogError(f"{path}: the summary's statistics disagree with its indexes")
    out_channels = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        try:
            fields = (None if ch.topic == EVENTS_TOPIC or schema is None
                      else fields_from_schema(schema.data))
        except FormatError as e:
            raise LogError(f"{path}: channel {ch.topic}: {e}") from None
        out_channels[ch.topic] = {"messages": counts.get(cid, 0),
                                  "schema": schema.name if schema else None, "fields": fields}
    some = stats.message_count > 0
    return {
        "path": str(path), "library": header.library, "profile": header.profile,
        "message_count": stats.message_count, "chunk_count": stats.chunk_count,
        "start_time": stats.message_start_time / 1e9 if some else None,
        "end_time": stats.message_end_time / 1e9 if some else None,
        "channels": out_channels, "metadata": metadata,
        "attachments": {a.name: {"media_type": a.media_type, "size": a.data_size, "log_time": a.log_time / 1e9}
                        for a in summary.attachment_indexes},
    }


SALVAGE_RECORD = "salvage"
"""Metadata record :func:`recover` adds: what was kept, what is missing and why the walk stopped."""
GAP_FACTOR = 1.5
"""A data channel has a gap where two kept messages are further apart than this many times its
median spacing. Data channels are written at one fixed rate, so a lost chunk shows as a spacing
of two or more periods; the last row, at t_end, may only come sooner than the grid."""


@dataclasses.dataclass
class Salvage:
    """What :func:`recover` kept and what it knows to be missing.

    Attributes:
        kept: topic -> messages kept, for every channel recovered.
        gaps: topic -> ``[(t_before, t_after, missing), ...]``: sim times [s] of the kept
            messages on either side of each hole in a data channel, and about how many
            messages at the channel's rate are missing between them.
        dropped_chunks: ``{"offset", "start", "end"}`` for every chunk that failed its checks
            (start/end: its messages' sim-time range [s] from the chunk's header, None when
            that header does not parse).
        promised: topic -> messages the input's ``run`` record says were written (None
            without a run record, the run did not finish, or when it states no counts).
        stopped: why the walk ended (the data section's end, a truncation, a record that does
            not parse).
        ended: the walk reached the data section's end (not truncated or cut short).
        run_record: the input's ``run`` record survived.
    """

    kept: dict[str, int]
    gaps: dict[str, list[tuple[float, float, int]]]
    dropped_chunks: list[dict]
    promised: dict[str, int] | None
    stopped: str
    ended: bool
    run_record: bool = False

    @property
    def missing(self) -> dict[str, int]:
        """topic -> messages the run record promised and the salvage lacks (empty without one)."""
        if not self.promised:
            return {}
        return {t: n - self.kept.get(t, 0) for t, n in self.promised.items() if n != self.kept.get(t, 0)}

    @property
    def data_complete(self) -> bool:
        """Every message the run record promises was kept, with no chunk dropped and no gap."""
        return self.promised is not None and not self.missing and not self.dropped_chunks and not self.gaps

    def to_json(self) -> dict:
        return {"kept": self.kept, "gaps": {t: [list(g) for g in v] for t, v in self.gaps.items()},
                "dropped_chunks": self.dropped_chunks, "promised": self.promised, "missing": self.missing,
                "stopped": self.stopped, "ended": self.ended, "run_record": self.run_record,
                "data_complete": self.data_complete}

    def describe(self) -> list[str]:
        """One line per problem (empty when the data are complete)."""
        lines = []
        for topic, gaps in self.gaps.items():
            where = ", ".join(f"{a:.6g}-{b:.6g} s (~{n} missing)" for a, b, n in gaps[:5])
            more = f" and {len(gaps) - 5} more" if len(gaps) > 5 else ""
            lines.append(f"{topic} has {len(gaps)} gap{'s' if len(gaps) > 1 else ''}: {where}{more}")
        for topic, n in self.missing.items():
            lines.append(f"{topic}: {self.kept.get(topic, 0)} of the {self.promised[topic]} messages "
                         f"the run record promises")
        for c in self.dropped_chunks:
            span = (f"sim time {c['start']:.6g}-{c['end']:.6g} s" if c["start"] is not None
                    else "its time range unreadable")
            lines.append(f"damaged chunk at offset {c['offset']} dropped ({span})")
        if not self.run_record:
            lines.append("no run record: the run did not finish, or its end was lost; "
                         "status, steps and metrics are unknown")
        elif self.promised is None:
            lines.append("the run record states no message counts: whether data are missing is unknown")
        if not self.ended:
            lines.append(self.stopped)
        return lines


def recover(in_path, out_path, *, force: bool = False) -> Salvage:
    """Salvages an unfinished (``.partial``), truncated or damaged log into a valid MCAP.

    Walks the records from the start and keeps, in order, every schema, channel, metadata
    record, attachment (own CRC checked) and every complete chunk whose size and CRC check
    (its messages). A chunk that fails its checks is dropped and the walk goes on after it;
    the walk stops at the data section's end, at a record that runs past the end of the file
    (the usual truncation) or at one that does not parse. Messages of a channel whose channel
    record was lost are dropped.

    What is missing is said, never hidden: a ``salvage`` metadata record (:class:`Salvage`,
    ``to_json``) lists the gaps in each data channel, the dropped chunks, the counts the run
    record promised and why the walk stopped; a surviving ``run`` record whose promised data
    are not all there gets status ``salvaged`` (the original under ``recorded_status``).

    The output is written through :func:`el_harness.safeout.write_new`: an existing ``out_path``
    is never replaced (with ``force``, only a regular file is), and the input is never
    opened for writing or deleted, whatever its name.

    Args:
        in_path: the damaged file.
        out_path: where the valid MCAP goes; must not exist (or ``force``).
        force: replace an existing regular file at ``out_path``.

    Returns:
        What was kept and what is missing.

    Raises:
        LogError: the input is not an MCAP (empty, no magic, no header) or cannot be read.
        InputError: the output exists, is not a regular file, or cannot be written.
    """
    from el_harness import safeout

    in_path, out_path = pathlib.Path(in_path), pathlib.Path(out_path)
    safeout.check_target(out_path, force=force)  # before reading a possibly large input
    with contextlib.suppress(OSError):
        if os.path.samefile(out_path, in_path):  # the same name, a symlink or a hard link to it
            raise InputError(f"{out_path}: recover would replace its own input; name a new file")
    buf = _read_bytes(in_path)
    if not buf:
        raise LogError(f"{in_path}: empty file, nothing to recover")
    if buf[:8] != MAGIC:
        raise LogError(f"{in_path}: not an MCAP file (no MCAP magic at offset 0), nothing to recover")
    try:
        first = next(iter_records(buf, 8, len(buf)))
        if first[1] != Opcode.HEADER:
            raise FormatError(8, f"first record is {opname(first[1])}, not Header")
        header = parse(Header, buf, first[0], first[2], first[3])
    except (StopIteration, FormatError) as e:
        raise LogError(f"{in_path}: no MCAP header record at offset 8 "
                       f"({e if isinstance(e, FormatError) else 'file ends'}), nothing to recover") from None
    try:
        return safeout.write_new(out_path, lambda f: _salvage(buf, first[3], header, f), force=force)
    except _SAFETY_NET as e:
        raise LogError(f"{in_path}: recovery failed ({type(e).__name__}: {e})") from None


# --- read_log ---------------------------------------------------------------------------------

class _Summary:
    def __init__(self):
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.statistics: Statistics | None = None
        self.chunk_count = 0
        self.chunk_offsets: list[int] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []


def _read_log(path: pathlib.Path, buf: bytes, wanted: set[str] | None) -> LogData:
    size = len(buf)
    _check_ends(path, buf, size)
    tail = buf[size - 8 - FOOTER_SIZE:size - 8]
    summary_start, footer_off = _footer(path, tail, size)
    _check_summary_crc(path, buf[summary_start:footer_off + 25], tail)
    data_end = summary_start - DATA_END_SIZE
    if data_end < 8 or REC_HEADER.unpack_from(buf, data_end) != (Opcode.DATA_END, 4):
        raise FormatError(data_end, "no DataEnd record before the summary")
    (data_crc,) = struct.unpack_from("<I", buf, data_end + 9)
    if data_crc == 0:
        raise FormatError(data_end, "the data section has no CRC (not written by this harness's "
                                    "writer); damage could not be detected")
    crc = zlib.crc32(memoryview(buf)[:data_end])
    if crc != data_crc:
        raise FormatError(data_end, f"data-section CRC mismatch (stored 0x{data_crc:08x}, computed "
                                    f"0x{crc:08x}): the file is damaged")
    summary = _parse_summary(buf[summary_start:footer_off], summary_start, footer_off - summary_start,
                             parse_chunk_indexes=True)

    scan = _DataScan(wanted)
    records = iter_records(buf, 8, data_end)
    for off, op, body, end in records:
        if off == 8:
            if op != Opcode.HEADER:
                raise FormatError(off, f"first record is {opname(op)}, not Header")
            parse(Header, buf, off, body, end)
        elif op == Opcode.CHUNK:
            scan.chunk(chunk_data(parse(Chunk, buf, off, body, end), off), off)
        elif op == Opcode.MESSAGE_INDEX:
            continue
        elif op == Opcode.SCHEMA:
            scan.schema(parse(Schema, buf, off, body, end), off)
        elif op == Opcode.CHANNEL:
            scan.channel(parse(Channel, buf, off, body, end), off)
        elif op == Opcode.MESSAGE:
            scan.records(buf[body - 9:end], off)
        elif op == Opcode.METADATA:
            scan.metadata.append((off, parse(Metadata, buf, off, body, end)))
        elif op == Opcode.ATTACHMENT:
            if not attachment_crc_ok(buf, body, end):
                raise FormatError(off, "attachment CRC mismatch")
            scan.attachments.append((off, parse(Attachment, buf, off, body, end)))
        elif op in _SUMMARY_OPCODES:
            raise FormatError(off, f"unexpected {opname(op)} record in the data section")
    if scan.header_missing(buf):
        raise FormatError(8, "no Header record")
    _cross_check(scan, summary)
    return _decode(path, scan, summary, wanted)


class _DataScan:
    """What the data section holds: schemas, channels, per-channel messages, metadata."""

    def __init__(self, wanted: set[str] | None):
        self.wanted = wanted
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.store: dict[int, tuple[list, list] | None] = {}
        self.skipped: collections.Counter = collections.Counter()
        self.chunk_offsets: list[int] = []
        self.metadata: list[tuple[int, Metadata]] = []
        self.attachments: list[tuple[int, Attachment]] = []
        self.min_time: int | None = None
        self.max_time: int | None = None

    @staticmethod
    def header_missing(buf: bytes) -> bool:
        return len(buf) < 17 or buf[8] != Opcode.HEADER

    def schema(self, s: Schema, off: int) -> None:
        old = self.schemas.setdefault(s.id, s)
        if old != s:
            raise FormatError(off, f"schema {s.id} is defined twice, differently")

    def channel(self, c: Channel, off: int) -> None:
        old = self.channels.setdefault(c.id, c)
        if old != c:
            raise FormatError(off, f"channel {c.id} is defined twice, differently")
        if old is c:
            want = self.wanted is None or c.topic in self.wanted or c.topic == EVENTS_TOPIC
            self.store[c.id] = ([], []) if want else None

    def chunk(self, raw: bytes, off: int) -> None:
        self.chunk_offsets.append(off)
        try:
            self.records(raw, off)
        except FormatError as e:
            raise FormatError(off, f"in chunk: {e}") from None

    def records(self, raw: bytes, off: int) -> None:
        """Splits a run of records (a chunk's content) into per-channel message payloads."""
        rec, msg = REC_HEADER.unpack_from, MSG_HEADER.unpack_from
        store_get, skipped = self.store.get, self.skipped
        missing = object()
        lo = hi = None
        pos, n = 0, len(raw)
        while pos < n:
            if n - pos < 9:
                raise FormatError(off, f"record header cut off at +{pos}")
            op, length = rec(raw, pos)
            body = pos + 9
            end = body + length
            if end > n:
                raise FormatError(off, f"{opname(op)} record at +{pos} runs past the chunk's end")
            if op == 5:
                if length < 22:
                    raise FormatError(off, f"message record at +{pos} is {length} bytes, < 22")
                cid, _seq, lt, _pt = msg(raw, body)
                s = store_get(cid, missing)
                if s is None:
                    skipped[cid] += 1
                elif s is missing:
                    raise FormatError(off, f"message at +{pos} on channel {cid}, which is not defined before it")
                else:
                    s[0].append(raw[body + 22:end])
                    s[1].append(lt)
                if lo is None:
                    lo = hi = lt
                elif lt < lo:
                    lo = lt
                elif lt > hi:
                    hi = lt
            elif op == Opcode.SCHEMA:
                self.schema(parse(Schema, raw, pos, body, end), off)
            elif op == Opcode.CHANNEL:
                self.channel(parse(Channel, raw, pos, body, end), off)
            pos = end
        if lo is not None:
            self.min_time = lo if self.min_time is None else min(self.min_time, lo)
            self.max_time = hi if self.max_time is None else max(self.max_time, hi)

    def count(self, cid: int) -> int:
        s = self.store.get(cid)
        return len(s[1]) if s is not None else self.skipped[cid]


def _cross_check(scan: _DataScan, summary: _Summary) -> None:
    """The summary must describe exactly what the data section holds."""
    for sid, s in scan.schemas.items():
        if summary.schemas.get(sid) != s:
            raise FormatError(None, f"schema {sid} ({s.name}) differs between data section and summary")
    for cid, c in scan.channels.items():
        if summary.channels.get(cid) != c:
            raise FormatError(None, f"channel {cid} ({c.topic}) differs between data section and summary")
    for cid, c in summary.channels.items():
        scan.channels.setdefault(cid, c)
        if cid not in scan.store:
            want = scan.wanted is None or c.topic in scan.wanted or c.topic == EVENTS_TOPIC
            scan.store[cid] = ([], []) if want else None
    for sid, s in summary.schemas.items():
        scan.schemas.setdefault(sid, s)
    stats = summary.statistics
    if stats is None:
        raise FormatError(None, "the summary has no statistics record")
    counts = {cid: scan.count(cid) for cid in scan.channels}
    for cid in set(counts) | set(stats.channel_message_counts):
        have, said = counts.get(cid, 0), stats.channel_message_counts.get(cid, 0)
        if have != said:
            topic = scan.channels[cid].topic if cid in scan.channels else f"id {cid}"
            raise FormatError(None, f"channel {topic} has {have} messages, the summary says {said}")
    total = sum(counts.values())
    checks = [("messages", total, stats.message_count),
              ("chunks", len(scan.chunk_offsets), stats.chunk_count),
              ("chunk indexes", scan.chunk_offsets, summary.chunk_offsets),
              ("metadata records", len(scan.metadata), stats.metadata_count),
              ("metadata indexes", [(o, m.name) for o, m in scan.metadata],
               [(i.offset, i.name) for i in summary.metadata_indexes]),
              ("attachments", len(scan.attachments), stats.attachment_count),
              ("attachment indexes", [(o, a.name) for o, a in scan.attachments],
               [(i.offset, i.name) for i in summary.attachment_indexes]),
              ("channels", len(scan.channels), stats.channel_count),
              ("schemas", len(scan.schemas), stats.schema_count)]
    if total:
        checks.append(("message time range", (scan.min_time, scan.max_time),
                       (stats.message_start_time, stats.message_end_time)))
    for what, have, said in checks:
        if have != said:
            raise FormatError(None, f"{what}: the data section has {short(have, 80)}, the summary says {short(said, 80)}")


def _decode(path: pathlib.Path, scan: _DataScan, summary: _Summary, wanted: set[str] | None) -> LogData:
    topics: dict[str, int] = {}
    for cid, c in scan.channels.items():
        if c.topic in topics:
            raise FormatError(None, f"two channels have topic {c.topic}")
        topics[c.topic] = cid
    if wanted is not None:
        missing = sorted(wanted - topics.keys())
        if missing:
            raise FormatError(None, f"no channel {', '.join(missing)} in the log "
                                    f"(it has {', '.join(sorted(topics))})")
    out = LogData(channels={}, events=[], metadata={}, attachments={}, message_counts={}, path=path)
    for topic, cid in topics.items():
        c = scan.channels[cid]
        out.message_counts[topic] = scan.count(cid)
        schema = scan.schemas.get(c.schema_id)
        if c.message_encoding != MESSAGE_ENCODING or schema is None or schema.encoding != SCHEMA_ENCODING:
            raise FormatError(None, f"channel {topic} is not JSON with a JSON schema")
        store = scan.store[cid]
        if topic == EVENTS_TOPIC:
            if schema.name != EVENT_SCHEMA_NAME:
                raise FormatError(None, f"{EVENTS_TOPIC} has schema {schema.name!r}, not {EVENT_SCHEMA_NAME}")
            for i, (data, lt) in enumerate(zip(*store)):
                ev = _in_channel(topic, decode_event, data, i)
                if _ns(ev["t"]) != lt:
                    raise FormatError(None, f"channel {topic}: event {i} has t {ev['t']!r} but log_time {lt}")
                out.events.append(ev)
            continue
        fields = _in_channel(topic, fields_from_schema, schema.data)
        out.fields[topic] = fields
        if store is None:
            continue
        arrays = _in_channel(topic, ChannelFormat(topic, fields).decode, store[0])
        _check_times(topic, arrays["t"], store[1])
        out.channels[topic] = arrays
    for off, md in scan.metadata:
        if md.name in out.metadata:
            raise FormatError(off, f"metadata {md.name!r} appears twice")
        try:
            out.metadata[md.name] = decode_metadata(md.metadata)
        except FormatError as e:
            raise FormatError(off, f"metadata {md.name!r}: {e}") from None
    for off, att in scan.attachments:
        if att.name in out.attachments:
            raise FormatError(off, f"attachment {att.name!r} appears twice")
        out.attachments[att.name] = att.data
    return out


def _in_channel(topic: str, fn, *args):
    try:
        return fn(*args)
    except FormatError as e:
        raise FormatError(None, f"channel {topic}: {e}") from None


def _ns(t) -> int | None:
    try:
        return int(round(t * 1e9)) if t >= 0 else None
    except (OverflowError, ValueError, TypeError):
        return None


def _check_times(topic: str, t: np.ndarray, lts: list[int]) -> None:
    if not t.size:
        return
    ns = t * 1e9
    ok = np.isfinite(ns) & (ns >= 0) & (ns < 2.0**64)
    if ok.all():
        ok = np.round(ns).astype(np.uint64) == np.asarray(lts, dtype=np.uint64)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise FormatError(None, f"channel {topic}: message {i} has t {t[i]!r} but log_time {lts[i]} ns")


# --- layout, footer, summary ------------------------------------------------------------------

def _read_bytes(path: pathlib.Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None


def _check_ends(path: pathlib.Path, head: bytes, size: int, f=None) -> None:
    if size == 0:
        raise LogError(f"{path}: empty file, not an MCAP log")
    if head[:8] != MAGIC:
        raise LogError(f"{path}: not an MCAP file (no MCAP magic at offset 0)")
    if f is not None:
        f.seek(size - 8)
        end = f.read(8)
    else:
        end = head[-8:]
    if size < _MIN_SIZE or end != MAGIC:
        raise LogError(f"{path}: truncated or unfinished MCAP ({size} bytes, no footer magic at the "
                       f"end); 'harness recover' salvages its complete chunks")


def _footer(path: pathlib.Path, tail: bytes, size: int) -> tuple[int, int]:
    footer_off = size - 8 - FOOTER_SIZE
    if REC_HEADER.unpack_from(tail, 0) != (Opcode.FOOTER, 20):
        raise LogError(f"{path}: no footer record at offset {footer_off} (damaged or truncated)")
    summary_start, _summary_offsets, _crc = struct.unpack_from("<QQI", tail, 9)
    if summary_start == 0:
        raise LogError(f"{path}: the log has no summary section (not written by this harness?)")
    if not 8 + DATA_END_SIZE < summary_start <= footer_off:
        raise LogError(f"{path}: footer at offset {footer_off} points to a summary at {summary_start}, "
                       f"outside the file (damaged)")
    return summary_start, footer_off


def _check_summary_crc(path: pathlib.Path, summary_and_footer: bytes, tail: bytes) -> None:
    """``summary_and_footer``: summary section plus the footer's first 25 bytes."""
    (stored,) = struct.unpack_from("<I", tail, 25)
    crc = zlib.crc32(summary_and_footer)
    if stored == 0 or crc != stored:
        raise LogError(f"{path}: summary CRC mismatch (stored 0x{stored:08x}, computed 0x{crc:08x}): "
                       f"the summary or footer is damaged")


def _parse_summary(sec: bytes, base: int, end: int, *, parse_chunk_indexes: bool) -> _Summary:
    """The summary records in ``sec[:end]``; ``sec`` starts at file offset ``base``."""
    out = _Summary()
    for off, op, body, stop in iter_records(sec, 0, end):
        where = base + off
        try:
            if op == Opcode.SCHEMA:
                s = parse(Schema, sec, where, body, stop)
                out.schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = parse(Channel, sec, where, body, stop)
                out.channels[c.id] = c
            elif op == Opcode.STATISTICS:
                out.statistics = parse(Statistics, sec, where, body, stop)
            elif op == Opcode.CHUNK_INDEX:
                out.chunk_count += 1
                if parse_chunk_indexes:
                    out.chunk_offsets.append(parse(ChunkIndex, sec, where, body, stop).chunk_start_offset)
            elif op == Opcode.METADATA_INDEX:
                out.metadata_indexes.append(parse(MetadataIndex, sec, where, body, stop))
            elif op == Opcode.ATTACHMENT_INDEX:
                out.attachment_indexes.append(parse(AttachmentIndex, sec, where, body, stop))
        except FormatError as e:
            raise FormatError(where, f"summary: {e}") from None
    return out


def _parse_header(head: bytes) -> Header:
    records = iter_records(head, 8, len(head))
    try:
        off, op, body, end = next(records)
    except StopIteration:
        raise FormatError(8, "no Header record") from None
    except FormatError:
        raise FormatError(8, "Header record does not fit in its first 64 KiB") from None
    if op != Opcode.HEADER:
        raise FormatError(8, f"first record is {opname(op)}, not Header")
    return parse(Header, head, off, body, end)


def _parse_indexed(rec: bytes, offset: int, opcode: int, record_type):
    if len(rec) < 9 or rec[0] != opcode:
        raise FormatError(offset, f"index points to offset {offset}, which holds no {record_type.__name__} record")
    (length,) = struct.unpack_from("<Q", rec, 1)
    if length != len(rec) - 9:
        raise FormatError(offset, f"{record_type.__name__} record length disagrees with its index")
    return parse(record_type, rec, offset, 9, len(rec))


def _where(path: pathlib.Path, e: FormatError) -> str:
    return f"{path}: {e}" + (f" (record at offset {e.offset})" if e.offset is not None else "")


# --- recover ----------------------------------------------------------------------------------

def _salvage(buf: bytes, pos: int, header: Header, stream) -> Salvage:
    w = open_mcap_writer(stream, "zstd")
    w.start(header.profile, header.library)
    schemas: dict[int, Schema] = {}
    schema_ids: dict[int, int] = {}
    channels: dict[int, Channel] = {}
    channel_ids: dict[int, int] = {}
    kept: dict[str, int] = {}
    times: dict[str, list[int]] = {}
    metadata: list[Metadata] = []
    dropped: list[dict] = []

    def add_schema(s: Schema) -> None:
        if s.id not in schemas:
            schemas[s.id] = s
            schema_ids[s.id] = w.register_schema(s.name, s.encoding, s.data)

    def add_channel(c: Channel) -> None:
        if c.id in channels or (c.schema_id != 0 and c.schema_id not in schema_ids):
            return
        channels[c.id] = c
        channel_ids[c.id] = w.register_channel(c.topic, c.message_encoding,
                                               schema_ids.get(c.schema_id, 0), c.metadata)
        kept.setdefault(c.topic, 0)
        times.setdefault(c.topic, [])

    def add_messages(records: list) -> None:
        for r in records:
            if isinstance(r, Schema):
                add_schema(r)
            elif isinstance(r, Channel):
                add_channel(r)
            else:
                cid, seq, lt, pt, data = r
                if cid in channel_ids:
                    w.add_message(channel_ids[cid], lt, data, pt, seq)
                    topic = channels[cid].topic
                    kept[topic] += 1
                    times[topic].append(lt)

    end = len(buf)
    stopped, ended = f"the file ends at offset {end} without a DataEnd record (truncated)", False
    while pos < end:
        if end - pos < 9:
            stopped = f"the file ends inside a record header at offset {pos} (truncated)"
            break
        op, length = REC_HEADER.unpack_from(buf, pos)
        body = pos + 9
        stop = body + length
        if op in _SUMMARY_OPCODES:
            stopped, ended = "the data section's end", op == Opcode.DATA_END
            if not ended:
                stopped = f"a {opname(op)} record at offset {pos} ends the data section without DataEnd"
            break
        if length > end - body:
            stopped = f"the {opname(op)} record at offset {pos} runs past the end of the file (truncated)"
            break
        try:
            if op == Opcode.CHUNK:
                chunk = None
                try:
                    chunk = parse(Chunk, buf, pos, body, stop)
                    raw = chunk_data(chunk, pos)
                    records = _split_chunk(raw, pos)
                except FormatError:
                    dropped.append(_dropped(pos, chunk))
                else:
                    add_messages(records)
            elif op == Opcode.SCHEMA:
                add_schema(parse(Schema, buf, pos, body, stop))
            elif op == Opcode.CHANNEL:
                add_channel(parse(Channel, buf, pos, body, stop))
            elif op == Opcode.MESSAGE:
                add_messages(_split_chunk(buf[pos:stop], pos))
            elif op == Opcode.METADATA:
                metadata.append(parse(Metadata, buf, pos, body, stop))
            elif op == Opcode.ATTACHMENT:
                if attachment_crc_ok(buf, body, stop):
                    a = parse(Attachment, buf, pos, body, stop)
                    w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        except FormatError:
            # a record without a CRC that does not parse: nothing after it is trusted
            stopped = f"the {opname(op)} record at offset {pos} does not parse; nothing after it was read"
            break
        pos = stop
    run_md = next((md for md in metadata if md.name == "run"), None)
    promised = _promised_counts(run_md)
    gaps = {}
    for topic, lts in times.items():
        g = _gaps(lts) if topic != EVENTS_TOPIC else []
        if g:
            gaps[topic] = g
    result = Salvage(kept=kept, gaps=gaps, dropped_chunks=dropped, promised=promised, stopped=stopped, ended=ended,
                     run_record=run_md is not None)
    record = result.to_json()
    for md in metadata:
        if md.name == SALVAGE_RECORD:  # a salvaged log salvaged again: what was lost then stays said
            record["previous"] = _decoded(md)
        elif md is run_md and not result.data_complete and (run := _decoded(md)) is not None:
            if run.get("status") != SALVAGED:
                run["recorded_status"] = run.get("status")
                run["status"] = SALVAGED
            w.add_metadata(md.name, encode_metadata(run))
        else:
            w.add_metadata(md.name, md.metadata)
    w.add_metadata(SALVAGE_RECORD, encode_metadata(record))
    w.finish()
    return result


def _decoded(md: Metadata) -> dict | None:
    try:
        return decode_metadata(md.metadata)
    except FormatError:
        return None


def _dropped(offset: int, chunk: Chunk | None) -> dict:
    if chunk is None or chunk.message_end_time < chunk.message_start_time:
        return {"offset": offset, "start": None, "end": None}
    return {"offset": offset, "start": chunk.message_start_time / 1e9, "end": chunk.message_end_time / 1e9}


def _promised_counts(run_md: Metadata | None) -> dict[str, int] | None:
    """The run record's per-topic message counts, None without a (readable) run record."""
    if run_md is None:
        return None
    try:
        counts = decode_metadata(run_md.metadata).get("message_counts")
    except FormatError:
        return None
    if not isinstance(counts, dict) or not all(isinstance(v, int) for v in counts.values()):
        return None
    return {str(k): v for k, v in counts.items()}


def _gaps(lts: list[int]) -> list[tuple[float, float, int]]:
    """Holes in a fixed-rate channel: (t before, t after, ~messages missing); see GAP_FACTOR."""
    if len(lts) < 3:
        return []
    t = np.asarray(lts, dtype=np.int64)
    d = np.diff(t)
    nominal = float(np.median(d))
    if nominal <= 0:
        return []
    out = []
    for i in np.flatnonzero(d > GAP_FACTOR * nominal):
        out.append((t[i] / 1e9, t[i + 1] / 1e9, int(round(d[i] / nominal)) - 1))
    return out


def _split_chunk(raw: bytes, off: int) -> list:
    """Every record of a chunk, parsed; FormatError (nothing kept) if any does not parse."""
    out = []
    for pos, op, body, end in iter_records(raw, 0, len(raw)):
        if op == Opcode.MESSAGE:
            if end - body < 22:
                raise FormatError(off, "message record shorter than its header")
            cid, seq, lt, pt = MSG_HEADER.unpack_from(raw, body)
            out.append((cid, seq, lt, pt, raw[body + 22:end]))
        elif op == Opcode.SCHEMA:
            out.append(parse(Schema, raw, off, body, end))
        elif op == Opcode.CHANNEL:
            out.append(parse(Channel, raw, off, body, end))
    return out

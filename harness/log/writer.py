"""Writing a run log: :class:`RunLogWriter` (format in :mod:`el_harness.log.format`).

The file is written as ``<name>.mcap.partial`` and renamed to ``<name>.mcap`` by
:meth:`RunLogWriter.close` once the MCAP summary and footer are on disk, so a file without
``.partial`` is always finished.

Crash safety: samples are grouped in windows of ``flush_interval`` seconds of *simulation*
time (``[k I, (k+1) I)``). The first sample (or event) of a new window first closes the
chunk in progress and writes and fsyncs the file. Everything of earlier windows is then on
disk, so a SIGKILL loses at most the window in progress (under ``flush_interval`` of sim
time) when channels are written in step, as the runner does (every channel's block for a
time span before the next span). ``recover`` turns the unfinished file back into a valid
MCAP with every complete chunk.

Errors: every failure is a :class:`~el_harness.errors.LogError` with one line naming the file.
After an OS error (ENOSPC, EIO, ...) the writer writes nothing more, so the ``.partial`` file
stays a byte prefix of a valid MCAP and ``recover`` can salvage it.

Speed: one block of ``n`` samples costs one numpy stack, one compiled pass writing its JSON
texts (floats as ``repr``, :mod:`el_harness.log.float_text`) and one packed MCAP record per
sample, appended to the library's chunk builder in bulk (``_append_messages``; falls back to
``Writer.add_message`` on an mcap version other than the tested 1.6.0). Measured in
``bench/log_bench.py``.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import json
import math
import os
import pathlib
import struct
import sys

import mcap.writer
import numpy as np
from mcap.opcode import Opcode
from mcap.records import MessageIndex

from el_harness.errors import LogError
from el_harness.log.format import (COMPRESSIONS, EVENT_SCHEMA_NAME, EVENTS_TOPIC, FIELD_NAME, LEVELS, LIBRARY,
                               MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING, TOPIC_NAME,
                               ChannelFormat, channel_format, encode_event, encode_metadata, event_schema,
                               log_times, open_mcap_writer)
from el_harness.safeout import fsync_dir

os_write = os.write
"""The one call that writes a log's bytes to its file: a seam where a test or a reliability
campaign puts a full disk or a short write."""
_DRAIN_BYTES = 8 << 20
"""Pending bytes after which the sink writes to the file even between flushes (bounds memory
when ``flush_interval`` is long; the file is then still a prefix of a valid MCAP)."""
_MAX_T = 2.0**64 / 1e9 * (1 - 1e-15)
FAST_APPEND = mcap.writer.__version__ == "1.6.0"
"""Whether the bulk append path may run: it copies mcap 1.6.0's chunk handling (byte-identical to
``add_message``, tested), so any other mcap version writes message by message."""
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")


class _FileSink:
    """The stream the mcap Writer writes to: memory until :meth:`drain`, then ``os.write``.

    After the first OS error it refuses every further write, so what is on disk stays a
    prefix of the stream the Writer produced.
    """

    def __init__(self, fd: int, name: pathlib.Path):
        self._fd: int | None = fd
        self._name = name
        self._pending: list[bytes] = []
        self._pending_bytes = 0
        self._pos = 0
        self.error: str | None = None

    def write(self, data) -> int:
        self.check()
        n = len(data)
        if n:
            self._pending.append(bytes(data))
            self._pos += n
            self._pending_bytes += n
            if self._pending_bytes >= _DRAIN_BYTES:
                self.drain()
        return n

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        self.drain()

    def check(self) -> None:
        if self.error is not None:
            raise LogError(self.error)
        if self._fd is None:
            raise LogError(f"{self._name}: the log file is closed")

    def fail(self, e: OSError, doing: str) -> LogError:
        if self.error is None:
            self.error = (f"{self._name}: cannot {doing}: {e.strerror or e}"
                          f" (errno {e.errno}); the partial file can be salvaged with recover")
        return LogError(self.error)

    def drain(self) -> None:
        self.check()
        if not self._pending:
            return
        data = b"".join(self._pending) if len(self._pending) > 1 else self._pending[0]
        self._pending.clear()
        self._pending_bytes = 0
        view = memoryview(data)
        done = 0
        try:
            while done < len(data):
                n = os_write(self._fd, view[done:])
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                done += n
        except OSError as e:
            raise self.fail(e, "write the log") from e
        finally:
            view.release()

    def fsync(self) -> None:
        self.check()
        try:
            os.fsync(self._fd)
        except OSError as e:
            if e.errno not in (errno.EINVAL, errno.EROFS, errno.ENOTSUP):  # not a regular file
                raise self.fail(e, "fsync the log") from e

    def close(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                os.close(fd)
            except OSError as e:
                raise self.fail(e, "close the log") from e


class _Channel:
    __slots__ = ("id", "format")

    def __init__(self, channel_id: int, fmt: ChannelFormat):
        self.id = channel_id
        self.format = fmt


class RunLogWriter:
    """Writes one run's MCAP log.

    Args:
        path: the finished log's name; must end in ``.mcap``. While writing, the file is
            ``<path>.partial``.
        flush_interval: simulation seconds per flush window (> 0; ``math.inf``: flush only
            on close). See the module docstring for what a crash loses.
        compression: chunk compression, ``"zstd"``, ``"lz4"`` or ``"none"``.

    Raises:
        LogError: bad arguments, or the file cannot be created.

    Also a context manager: leaving the ``with`` block closes the log, also when the block
    raised (the file is valid; the caller records the run's status in metadata). If the log
    itself cannot be finished then, the ``.partial`` file is left and a note is added to the
    exception in flight instead of replacing it.
    """

    def __init__(self, path: pathlib.Path, *, flush_interval: float = 0.5, compression: str = "zstd"):
        self.path = pathlib.Path(path)
        self.partial_path = self.path.with_name(self.path.name + ".partial")
        if self.path.suffix != ".mcap":
            raise LogError(f"{self.path}: a run log's name must end in .mcap")
        try:
            interval = float(flush_interval)
        except (TypeError, ValueError):
            interval = math.nan
        if not interval > 0:
            raise LogError(f"{self.path}: flush_interval must be > 0 simulation seconds, got {flush_interval!r}")
        self._interval = interval
        self._sink = None
        if compression not in COMPRESSIONS:
            raise LogError(f"{self.path}: compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        try:
            fd = os.open(self.partial_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise LogError(f"{self.partial_path}: cannot create the log: {e.strerror or e}") from e
        self._sink = _FileSink(fd, self.partial_path)
        self._mcap = open_mcap_writer(self._sink, compression)
        self._fast = FAST_APPEND and hasattr(self._mcap, "_Writer__chunk_builder")
        self._channels: dict[str, _Channel] = {}
        self._window = 0.0
        self._t_max = 0.0
        self._metadata_names: set[str] = set()
        self._attachment_names: set[str] = set()
        self._closed = False
        with self._guard("write the log header"):
            self._mcap.start(PROFILE, LIBRARY)
            sid = self._mcap.register_schema(EVENT_SCHEMA_NAME, SCHEMA_ENCODING,
                                             json.dumps(event_schema(), indent=1).encode())
            self._events_id = self._mcap.register_channel(EVENTS_TOPIC, MESSAGE_ENCODING, sid)
            self._sink.drain()

    # -- declaring ------------------------------------------------------------------------

    def add_channel(self, topic: str, fields: dict[str, int]) -> None:
        """Declares a data channel.

        Args:
            topic: ``/name`` (letters, digits, ``_``, ``/``), not ``/events``, not declared yet.
            fields: field name -> width (int >= 1) in message order, e.g. ``{"q": 2, "qvel": 2}``.
                Each message also has the float ``t`` (sim time, s), which is not a field name.

        Raises:
            LogError: a bad or duplicate topic or field, or a write error.
        """
        if not isinstance(topic, str) or not TOPIC_NAME.match(topic) or topic == EVENTS_TOPIC:
            raise LogError(f"{self.path}: bad channel topic {topic!r} (want /name, not {EVENTS_TOPIC})")
        if topic in self._channels:
            raise LogError(f"{self.path}: channel {topic} is already declared")
        try:
            items = list(dict(fields).items())
        except (TypeError, ValueError):
            raise LogError(f"{self.path}: fields of {topic} must be a dict name -> width") from None
        for k, w in items:
            if not isinstance(k, str) or not FIELD_NAME.match(k) or k == "t":
                raise LogError(f"{self.path}: bad field name {k!r} in {topic} (an identifier, not 't')")
            if type(w) not in (int, np.int64, np.int32) or w < 1:
                raise LogError(f"{self.path}: width of {topic}.{k} must be an int >= 1, got {w!r}")
        fmt = channel_format(topic, {k: int(w) for k, w in items})
        with self._guard(f"declare channel {topic}"):
            sid = self._mcap.register_schema(fmt.schema_name, SCHEMA_ENCODING, fmt.schema)
            cid = self._mcap.register_channel(topic, MESSAGE_ENCODING, sid)
        self._channels[topic] = _Channel(cid, fmt)

    # -- writing --------------------------------------------------------------------------

    def write(self, topic: str, t: np.ndarray, **fields: np.ndarray) -> None:
        """Appends a block of ``n`` samples to a declared channel.

        Args:
            topic: a channel declared with :meth:`add_channel`.
            t: ``(n,)`` simulation times (s), finite and >= 0.
            **fields: every declared field, each ``(n, width)`` float64 (converted with
                ``np.asarray``); NaN and ±inf are allowed.

        Raises:
            LogError: unknown topic, missing or unexpected fields, wrong shapes, bad times,
                or an OS error while writing.
        """
        ch = self._channels.get(topic)
        if ch is None:
            raise LogError(f"{self.path}: no channel {topic!r} declared (add_channel first)")
        fmt = ch.format
        try:
            t = np.asarray(t, dtype=np.float64)
            if t.ndim != 1:
                raise ValueError(f"t has shape {t.shape}, want (n,)")
            n = t.shape[0]
            if fields.keys() != fmt.fields.keys():
                missing = sorted(fmt.fields.keys() - fields.keys())
                extra = sorted(fields.keys() - fmt.fields.keys())
                raise ValueError(f"fields missing {missing}, unexpected {extra}")
            block = np.empty((n, fmt.columns))
            block[:, 0] = t
            col = 1
            for k, w in fmt.fields.items():
                a = np.asarray(fields[k], dtype=np.float64)
                if a.shape != (n, w):
                    raise ValueError(f"{k} has shape {a.shape}, want ({n}, {w})")
                block[:, col:col + w] = a
                col += w
        except (ValueError, TypeError) as e:
            raise LogError(f"{self.path}: bad block for {topic}: {e}") from None
        self._write(topic, ch, block)

    def write_block(self, topic: str, block: np.ndarray) -> None:
        """Appends a block already laid out as the channel's messages: what :meth:`write`
        assembles from its arguments, the same checks and the same bytes.

        Args:
            topic: a channel declared with :meth:`add_channel`.
            block: ``(n, 1 + sum(widths))`` float64: the times ``t`` (s), then each declared
                field's columns in declaration order.

        Raises:
            LogError: unknown topic, wrong shape, bad times, or an OS error while writing.
        """
        ch = self._channels.get(topic)
        if ch is None:
            raise LogError(f"{self.path}: no channel {topic!r} declared (add_channel first)")
        try:
            block = np.asarray(block, dtype=np.float64)
        except (ValueError, TypeError) as e:
            raise LogError(f"{self.path}: bad block for {topic}: {e}") from None
        if block.ndim != 2 or block.shape[1] != ch.format.columns:
            raise LogError(f"{self.path}: bad block for {topic}: shape {block.shape}, want (n, {ch.format.columns})")
        self._write(topic, ch, block)

    def _write(self, topic: str, ch: _Channel, block: np.ndarray) -> None:
        fmt = ch.format
        n = block.shape[0]
        if n == 0:
            return
        t = block[:, 0]
        if not (np.isfinite(t).all() and t.min() >= 0.0 and t.max() < _MAX_T):
            raise LogError(f"{self.path}: bad block for {topic}: t must be finite and in [0, 1.8e10) s")
        lts = log_times(t)
        payloads = fmt.encode(block)
        with self._guard(f"write {topic}"):
            windows = np.floor(t / self._interval)
            start = 0
            while start < n:
                if windows[start] > self._window:
                    self._flush()
                    self._window = float(windows[start])
                later = np.flatnonzero(windows[start:] > self._window)
                stop = start + int(later[0]) if later.size else n
                self._append(ch.id, lts[start:stop], payloads[start:stop])
                start = stop
            self._t_max = max(self._t_max, float(t.max()))

    def event(self, t: float, level: str, name: str, message: str) -> None:
        """Logs an event on ``/events`` (``foxglove.Log`` shape; ``file``/``line`` = caller's).

        Args:
            t: simulation time (s), finite and >= 0.
            level: ``"DEBUG"``, ``"INFO"``, ``"WARNING"``, ``"ERROR"`` or ``"FATAL"`` (any case).
            name: the component that reports it (e.g. ``"runner"``).
            message: one line of text.

        Raises:
            LogError: a bad level or time, or an OS error while writing.
        """
        lvl = LEVELS.get(str(level).upper())
        if lvl is None:
            raise LogError(f"{self.path}: event level {level!r} is not one of {list(LEVELS)}")
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        if not (math.isfinite(t) and 0.0 <= t < _MAX_T):
            raise LogError(f"{self.path}: event time must be finite and >= 0, got {t!r}")
        frame = sys._getframe(1)
        lt = int(round(t * 1e9))
        data = encode_event(t, lt, lvl, str(name), str(message),
                            os.path.basename(frame.f_code.co_filename), frame.f_lineno)
        with self._guard("write an event"):
            window = math.floor(t / self._interval)
            if window > self._window:
                self._flush()
                self._window = float(window)
            self._mcap.add_message(self._events_id, lt, data, lt)
            self._t_max = max(self._t_max, t)

    def metadata(self, name: str, record: dict) -> None:
        """Adds an MCAP metadata record, written to disk at once, after everything written before
        it (the chunk in progress is closed first).

        Args:
            name: unique per log (e.g. ``"run"``, ``"result"``).
            record: str keys; str values are stored as they are, others as JSON
                (numpy scalars and arrays included), decoded back by ``read_log``.

        Raises:
            LogError: a duplicate name, a value JSON cannot encode, or an OS error.
        """
        if not isinstance(name, str) or not name:
            raise LogError(f"{self.path}: metadata name must be a non-empty string, got {name!r}")
        if name in self._metadata_names:
            raise LogError(f"{self.path}: metadata {name!r} is already written")
        try:
            values = encode_metadata(record)
        except (ValueError, AttributeError) as e:
            raise LogError(f"{self.path}: metadata {name!r}: {e}") from None
        with self._guard(f"write metadata {name!r}"):
            # The chunk in progress goes to disk first: a record (the run's status, counts) must
            # never be on disk ahead of data written before it, or a salvaged log would claim
            # more than it holds (found by SIGKILL during close).
            self._mcap.flush()
            self._mcap.add_metadata(name, values)
            self._sink.drain()
            self._sink.fsync()
        self._metadata_names.add(name)

    def attachment(self, name: str, media_type: str, data: bytes) -> None:
        """Adds an attachment (log_time = latest sim time written), written to disk at once.

        Raises:
            LogError: a duplicate name, data that is not bytes, or an OS error.
        """
        if not isinstance(name, str) or not name or not isinstance(media_type, str):
            raise LogError(f"{self.path}: attachment name and media type must be strings")
        if name in self._attachment_names:
            raise LogError(f"{self.path}: attachment {name!r} is already written")
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise LogError(f"{self.path}: attachment {name!r} data must be bytes, got {type(data).__name__}")
        with self._guard(f"write attachment {name!r}"):
            self._mcap.flush()  # after everything written before it (see metadata)
            self._mcap.add_attachment(0, int(round(self._t_max * 1e9)), name, media_type, bytes(data))
            self._sink.drain()
            self._sink.fsync()
        self._attachment_names.add(name)

    def close(self) -> pathlib.Path:
        """Finishes the MCAP (summary, footer), fsyncs, renames ``.partial`` to the final name.

        Returns:
            The final path. Calling again returns it again.

        Raises:
            LogError: the log could not be finished (an earlier or a new OS error); the
                ``.partial`` file is left for ``recover``.
        """
        if self._closed:
            return self.path
        with self._guard("finish the log"):
            try:
                self._mcap.finish()
                self._sink.drain()
                self._sink.fsync()
                self._sink.close()
            except LogError:
                with contextlib.suppress(LogError):
                    self._sink.close()
                raise
            os.replace(self.partial_path, self.path)
            fsync_dir(self.path.parent)
        self._closed = True
        return self.path

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is None:
            self.close()
            return False
        try:
            self.close()
        except LogError as e:
            with contextlib.suppress(LogError):
                self._sink.close()
            exc.add_note(f"run log not finished: {e}")
        return False

    def __del__(self):
        # Never finishes the file here (an unfinished run stays .partial); only frees the fd.
        sink = getattr(self, "_sink", None)
        if sink is not None:
            with contextlib.suppress(Exception):
                sink.close()

    # -- internals ------------------------------------------------------------------------

    @contextlib.contextmanager
    def _guard(self, doing: str):
        if self._closed:
            raise LogError(f"{self.path}: the log is closed")
        self._sink.check()
        try:
            yield
        except LogError:
            raise
        except OSError as e:
            raise self._sink.fail(e, doing) from e

    def _flush(self) -> None:
        self._mcap.flush()  # closes the chunk in progress, hands everything to the sink, drains
        self._sink.fsync()

    def _append(self, channel_id: int, lts: list[int], payloads: list[bytes]) -> None:
        if self._fast:
            _append_messages(self._mcap, channel_id, lts, payloads)
        else:
            add = self._mcap.add_message
            for lt, data in zip(lts, payloads):
                add(channel_id, lt, data, lt)


class _PackedMessageIndex(MessageIndex):
    """A MessageIndex whose ``write`` packs all entries at once (same bytes as the library's,
    which makes two calls per entry)."""

    def write(self, stream) -> None:
        n = 2 * len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(struct.pack(f"<HI{n}Q", self.channel_id, 8 * n, *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


def _append_messages(writer: mcap.writer.Writer, channel_id: int, lts: list[int],
                     payloads: list[bytes]) -> None:
    """``writer.add_message(channel_id, lt, data, lt)`` for each message, in bulk.

    Does exactly what ``Writer.add_message`` and ``ChunkBuilder.add_message`` of mcap 1.6.0
    do (statistics, chunk time range, message index, record bytes, closing a chunk that
    grows past ``chunk_size``), with one packed header per message instead of ~20 calls;
    ``tests/test_log_writer.py`` checks the files are byte-identical to the public path.
    """
    cb = writer._Writer__chunk_builder
    stats = writer._Writer__statistics
    limit = writer._Writer__chunk_size
    maybe_finalize = writer._Writer__maybe_finalize_chunk
    pack = _MESSAGE_RECORD.pack
    n = len(lts)
    i = 0
    while i < n:
        rw = cb.record_writer
        pos = rw.count
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
        entries = index.records
        parts = []
        j = i
        while j < n:
            data = payloads[j]
            lt = lts[j]
            entries.append((lt, pos))
            parts.append(pack(5, 22 + len(data), channel_id, 0, lt, lt))
            parts.append(data)
            pos += 31 + len(data)
            j += 1
            if pos > limit:
                break
        seg = lts[i:j]
        lo, hi = min(seg), max(seg)
        cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
        cb.message_end_time = max(cb.message_end_time, hi)
        cb.num_messages += j - i
        stats.message_start_time = lo if stats.message_count == 0 else min(stats.message_start_time, lo)
        stats.message_end_time = max(stats.message_end_time, hi)
        stats.channel_message_counts[channel_id] += j - i
        stats.message_count += j - i
        rw.write(b"".join(parts))
        maybe_finalize()
        i = j

"""The run log's format: channels, schemas, the exact JSON encoding of samples, records.

A run log is an MCAP file (``mcap`` 1.6.0) whose messages are JSON (``message_encoding
"json"``) with a JSON schema (``"jsonschema"``) that Foxglove can plot:

* A **data channel** (``/state``, ``/tracking``, ...) has one message per sample:
  ``{"t": <sim time, s>, "<field>": [<float64> x width], ...}`` in the declared field order.
  Its schema is ``"type": "object"`` with ``t`` a number and each field a flat array of
  numbers with ``minItems == maxItems == width`` (no ``$ref``), so Foxglove plots
  ``/topic.field[i]``; the reader takes the widths back from the schema.
* **Events** are on ``/events`` in the shape of ``foxglove.Log`` (``timestamp {sec, nsec}``,
  ``level`` 1 DEBUG ... 5 FATAL, ``message``, ``name``, ``file``, ``line``) plus ``t``.
* ``log_time == publish_time == int(round(t * 1e9))`` nanoseconds of simulation time since
  the run started (Foxglove shows it against the Unix epoch: 1970-01-01 plus sim time).
* Floats are written with ``repr`` (shortest string that reads back to the same float64),
  so a log round-trips bit for bit. JSON has no NaN or infinity: NaN is written ``null``
  and ±inf ``±1e999`` (a valid JSON number that overflows to ±inf in Python and in
  JavaScript); ``null`` reads back as NaN. Schemas still say ``"type": "number"``: Foxglove
  rejects type lists such as ``["number", "null"]``, and shows ``null`` as a gap.
* Metadata values must be strings in MCAP: a non-string value is stored as its JSON text and
  the record gets a ``"__json__"`` entry listing those keys, so it decodes back exactly.
* Every byte is covered by a CRC: chunk CRCs, the data-section CRC in DataEnd (this writer
  enables it; the library default leaves it 0) and the summary CRC in the footer.

This module holds what writer, reader and salvage share: the encoders and decoders, and a
bounds-checked walk over MCAP records that parses each one with ``mcap.records``.
"""

from __future__ import annotations

import functools
import io
import json
import math
import re
import struct
import zlib
from collections.abc import Iterator, Mapping

import mcap.writer
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from el_harness import __version__
from el_harness.numfmt import json_default

MAGIC = b"\x89MCAP0\r\n"
LIBRARY = f"el-harness/{__version__}; {LIBRARY_IDENTIFIER}"
PROFILE = ""
EVENTS_TOPIC = "/events"
EVENT_SCHEMA_NAME = "foxglove.Log"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
JSON_KEYS_ENTRY = "__json__"
LEVELS = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
CHUNK_SIZE = 1 << 20
"""Uncompressed bytes after which the MCAP writer closes a chunk by itself (flushes, driven
by simulation time, normally close chunks earlier)."""
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
ZSTD_LEVEL = 1
"""zstd level of a log's chunks. mcap 1.6.0's writer has no level setting and compresses at
zstandard's default, 3; on the JSON rows the harness logs, level 1 is faster to write, smaller
and faster to read (``bench/log_compression_bench.py``; figures in docs/performance.md)."""


class _ZstdAtLevel:
    """What ``mcap.writer`` finds as its ``zstandard`` module: the writer's one use of it,
    ``zstandard.compress(chunk)``, at :data:`ZSTD_LEVEL`. Installed when this module is
    imported, so it holds for every mcap writer in the process (a level-1 chunk is read like
    any other); ``tests/test_log_writer.py`` checks the level reaches the file."""

    @staticmethod
    def compress(data: bytes) -> bytes:
        return zstandard.compress(data, level=ZSTD_LEVEL)


if getattr(mcap.writer, "zstandard", None) is zstandard:
    mcap.writer.zstandard = _ZstdAtLevel

FIELD_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
TOPIC_NAME = re.compile(r"/[A-Za-z0-9_][A-Za-z0-9_/]*\Z")
_ROWS_PER_FORMAT = 2048
_NON_FINITE = {math.inf: "1e999", -math.inf: "-1e999"}
REC_HEADER = struct.Struct("<BQ")
MSG_HEADER = struct.Struct("<HIQQ")
"""channel_id, sequence, log_time, publish_time: the 22 bytes before a message's data."""
MAX_CHUNK_BYTES = 1 << 30
"""Largest uncompressed chunk accepted (this writer's are ~1 MiB); bounds memory on damage."""
FOOTER_SIZE = 1 + 8 + 20
DATA_END_SIZE = 1 + 8 + 4


class FormatError(ValueError):
    """Damage or a format violation at a byte offset; the reader adds the file name."""

    def __init__(self, offset: int | None, message: str):
        super().__init__(message)
        self.offset = offset


def open_mcap_writer(stream, compression: str = "zstd") -> Writer:
    """An ``mcap.writer.Writer`` with this format's settings (all indexes, CRCs everywhere).

    Raises:
        ValueError: unknown compression name.
    """
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
    return Writer(stream, chunk_size=CHUNK_SIZE, compression=COMPRESSIONS[compression],
                  index_types=IndexType.ALL, enable_crcs=True, enable_data_crcs=True)


def log_times(t: np.ndarray) -> list[int]:
    """``int(round(t * 1e9))`` for each sim time ``t`` (s), as Python ints (ns)."""
    return np.round(t * 1e9).astype(np.uint64).tolist()


# --- data channels --------------------------------------------------------------------------

def channel_format(topic: str, fields: Mapping[str, int]) -> "ChannelFormat":
    """The ``ChannelFormat`` of (topic, fields), made once per process: a sweep writes the same
    few channels for every run, and building one (its JSON schema) costs more than a short
    run's logging (docs/performance.md)."""
    return _channel_format(topic, tuple((k, int(w)) for k, w in fields.items()))


@functools.lru_cache(maxsize=256)
def _channel_format(topic: str, fields: tuple) -> "ChannelFormat":
    return ChannelFormat(topic, dict(fields))


class ChannelFormat:
    """The encoding of one data channel: its schema and the JSON text of its messages.

    Args:
        topic: e.g. ``"/state"``.
        fields: field name -> width, in message order, e.g. ``{"q": 2, "qvel": 2}``.
    """

    def __init__(self, topic: str, fields: Mapping[str, int]):
        self.topic = topic
        self.fields = dict(fields)
        self.columns = 1 + sum(self.fields.values())
        self.keys = frozenset(("t", *self.fields))
        self.schema_name = "el_harness" + topic.replace("/", ".")
        self.schema = json.dumps(channel_schema(topic, self.fields), indent=1).encode()
        # The fixed text around the numbers: piece c before column c, the last after the last
        # column (``{"t":`` <t> ``,"q":[`` <q0> ``,`` <q1> ``],"qvel":[`` ... ``]}``).
        pieces = ['{"t":']
        for f, (k, w) in enumerate(self.fields.items()):
            pieces += [("]" if f else "") + f',"{k}":[', *[","] * (w - 1)]
        pieces.append("]}" if self.fields else "}")
        self._literals = np.frombuffer("".join(pieces).encode(), dtype=np.uint8).copy()
        self._starts = np.cumsum([0] + [len(p.encode()) for p in pieces], dtype=np.int64)

    def encode(self, block: np.ndarray) -> list[bytes]:
        """One JSON message per row, exactly the text of :func:`reference_encode`.

        Args:
            block: ``(n, 1 + sum(widths))`` float64, columns ``t`` then each field in order.

        Returns:
            ``n`` UTF-8 JSON texts; floats as ``repr``, NaN as ``null``, ±inf as ``±1e999``.
        """
        # imported here: numba takes 0.3 s to import, which reading a log does without
        from el_harness.log.float_text import MAX_NUMBER_BYTES, write_rows

        block = np.ascontiguousarray(block, dtype=np.float64)
        n = block.shape[0]
        if n == 0:
            return []
        out = np.empty(n * (self._literals.size + self.columns * MAX_NUMBER_BYTES + 1), dtype=np.uint8)
        end = write_rows(block, self._literals, self._starts, out)
        return out[:end].tobytes().split(b"\n")

    def decode(self, payloads: list[bytes]) -> dict[str, np.ndarray]:
        """The inverse of :meth:`encode` for the messages of one channel, in order.

        Returns:
            ``{"t": (n,), field: (n, width)}`` float64 arrays.

        Raises:
            FormatError: a message that is not JSON, lacks or adds a key, or holds anything
                but numbers (or null) in the declared widths; ``offset`` is the message index.
        """
        n = len(payloads)
        if n == 0:
            return {"t": np.empty(0), **{k: np.empty((0, w)) for k, w in self.fields.items()}}
        joined = b"[" + b",".join(payloads) + b"]"
        try:
            rows = json.loads(joined)
            if len(rows) != n:  # a payload holding "{...},{...}" joins into extra rows
                raise ValueError("messages do not join into one JSON value each")
        except (ValueError, RecursionError):
            i, err = _first_bad_json(payloads)
            raise FormatError(i, f"message {i} is not valid JSON ({err})") from None
        keys = self.keys
        for i, row in enumerate(rows):
            if row.__class__ is not dict or row.keys() != keys:
                got = sorted(row) if isinstance(row, dict) else type(row).__name__
                raise FormatError(i, f"message {i} has keys {got}, expected {sorted(keys)}")
        strict = b"true" in joined or b"false" in joined
        out = {"t": _numbers([r["t"] for r in rows], (n,), "t", strict)}
        for k, w in self.fields.items():
            out[k] = _numbers([r[k] for r in rows], (n, w), k, strict)
        return out


def reference_encode(fmt: ChannelFormat, block: np.ndarray) -> list[bytes]:
    """What :meth:`ChannelFormat.encode` writes, by Python's own ``repr`` (``%s`` of a float)
    through a ``%``-template per row: the definition that ``tests/test_float_text.py`` and
    ``bench/encode_bench.py`` hold the compiled encoder to; not used to write logs (~0.55 µs
    per float, ~7× the compiled one's)."""
    parts = ['"t":%s'] + [f'"{k}":[' + ",".join(["%s"] * w) + "]" for k, w in fmt.fields.items()]
    row = "{" + ",".join(parts) + "}"
    out: list[bytes] = []
    finite = bool(np.isfinite(block).all())
    for a in range(0, block.shape[0], _ROWS_PER_FORMAT):
        part = block[a:a + _ROWS_PER_FORMAT]
        values = part.ravel().tolist()
        if not finite:
            values = [v if v - v == 0.0 else _NON_FINITE.get(v, "null") for v in values]
        out += ("\n".join([row] * part.shape[0]) % tuple(values)).encode().split(b"\n")
    return out


def channel_schema(topic: str, fields: Mapping[str, int]) -> dict:
    """The JSON schema of a data channel (Foxglove rules: object, flat number arrays)."""
    props = {"t": {"type": "number", "description": "simulation time since the run started (s)"}}
    for k, w in fields.items():
        props[k] = {"type": "array", "items": {"type": "number"}, "minItems": w, "maxItems": w}
    return {"title": "el_harness" + topic.replace("/", "."),
            "description": f"{topic}: one message per sample. NaN is written null, ±inf ±1e999.",
            "type": "object", "properties": props, "required": list(props)}


def fields_from_schema(data: bytes) -> dict[str, int]:
    """Field widths back from a data channel's schema (inverse of :func:`channel_schema`).

    Raises:
        FormatError: not a schema this format writes.
    """
    try:
        schema = json.loads(data)
        props = schema["properties"]
        if schema.get("type") != "object" or props["t"].get("type") != "number":
            raise ValueError("no numeric t")
        fields = {}
        for k, p in props.items():
            if k == "t":
                continue
            w = p["minItems"]
            if (p != {"type": "array", "items": {"type": "number"}, "minItems": w, "maxItems": w}
                    or type(w) is not int or w < 1 or not FIELD_NAME.match(k)):
                raise ValueError(f"field {k!r}")
            fields[k] = w
        return fields
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as e:
        raise FormatError(None, f"schema is not a run-log channel schema ({e})") from None


def _numbers(values: list, shape: tuple, name: str, strict: bool) -> np.ndarray:
    """float64 array of JSON numbers (null -> NaN) of exactly ``shape``."""
    try:
        a = np.array(values)
    except (ValueError, TypeError):
        a = None
    if a is not None and a.shape == shape and not strict:
        if a.dtype == np.float64 or a.dtype.kind in "iu":
            return a.astype(np.float64, copy=False)
        if a.dtype == object:  # null (NaN) among the numbers
            flat = a.reshape(-1).tolist()
            if set(map(type, flat)) <= {float, int, type(None)}:
                try:
                    return np.array([math.nan if x is None else x for x in flat], dtype=np.float64).reshape(shape)
                except OverflowError:
                    pass
    # Slow path (NaN present, wrong shape, or something other than numbers): check each value.
    out = np.empty(shape)
    flat = out.reshape(-1)
    j = 0
    for i, v in enumerate(values):
        items = [v] if len(shape) == 1 else v
        if len(shape) == 2 and (items.__class__ is not list or len(items) != shape[1]):
            raise FormatError(i, f"message {i}: {name} is not a list of {shape[1]} numbers")
        for x in items:
            if x is None:
                x = math.nan
            elif x.__class__ is int:
                try:
                    x = float(x)
                except OverflowError:
                    raise FormatError(i, f"message {i}: {name} holds an integer out of float range") from None
            elif x.__class__ is not float:
                raise FormatError(i, f"message {i}: {name} holds {type(x).__name__} {x!r}, not a number")
            flat[j] = x
            j += 1
    return out


def _first_bad_json(payloads: list[bytes]) -> tuple[int, str]:
    for i, p in enumerate(payloads):
        try:
            json.loads(p)
        except (ValueError, RecursionError) as e:
            return i, str(e)
    return len(payloads), "messages do not join into a JSON array"


# --- events and metadata --------------------------------------------------------------------

def event_schema() -> dict:
    """``foxglove.Log`` (foxglove-sdk schemas/jsonschema/Log.json, core fields) plus ``t``."""
    levels = [{"title": "UNKNOWN", "const": 0}] + [{"title": k, "const": v} for k, v in LEVELS.items()]
    return {
        "title": EVENT_SCHEMA_NAME,
        "description": "A log message (harness event); t is the simulation time (s)",
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "title": "time",
                          "properties": {"sec": {"type": "integer", "minimum": 0},
                                         "nsec": {"type": "integer", "minimum": 0,
                                                  "maximum": 999999999}}},
            "level": {"title": "foxglove.LogLevel", "oneOf": levels},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
            "t": {"type": "number", "description": "simulation time since the run started (s)"},
        },
        "required": ["timestamp", "level", "message", "name", "file", "line", "t"],
    }


def encode_event(t: float, log_time: int, level: int, name: str, message: str, file: str,
                 line: int) -> bytes:
    sec, nsec = divmod(log_time, 1_000_000_000)
    return json.dumps({"timestamp": {"sec": sec, "nsec": nsec}, "level": level, "message": message,
                       "name": name, "file": file, "line": line, "t": t},
                      separators=(",", ":"), allow_nan=False).encode()


def decode_event(data: bytes, index: int) -> dict:
    """An event message back as a dict; raises FormatError unless it has the Log shape."""
    try:
        ev = json.loads(data)
    except (ValueError, RecursionError) as e:
        raise FormatError(index, f"event {index} is not valid JSON ({e})") from None
    ok = (isinstance(ev, dict) and isinstance(ev.get("timestamp"), dict)
          and isinstance(ev.get("level"), int) and isinstance(ev.get("message"), str)
          and isinstance(ev.get("name"), str) and isinstance(ev.get("t"), (int, float)))
    if not ok:
        raise FormatError(index, f"event {index} is not a foxglove.Log message with t")
    return ev


def encode_metadata(record: Mapping) -> dict[str, str]:
    """MCAP metadata (str -> str): strings as they are, other values as JSON text.

    Raises:
        ValueError: a non-string key, the reserved key ``"__json__"``, or a value JSON
            cannot encode.
    """
    out: dict[str, str] = {}
    encoded = []
    for k, v in record.items():
        if not isinstance(k, str):
            raise ValueError(f"metadata keys must be strings, got {k!r}")
        if k == JSON_KEYS_ENTRY:
            raise ValueError(f"metadata key {JSON_KEYS_ENTRY!r} is reserved")
        if isinstance(v, str):
            out[k] = v
        else:
            try:
                out[k] = json.dumps(v, default=json_default, sort_keys=False)
            except (TypeError, ValueError) as e:
                raise ValueError(f"metadata value of {k!r} cannot be JSON-encoded: {e}") from None
            encoded.append(k)
    if encoded:
        out[JSON_KEYS_ENTRY] = json.dumps(encoded)
    return out


def decode_metadata(values: Mapping[str, str]) -> dict:
    """The inverse of :func:`encode_metadata`; raises FormatError on a bad ``__json__``."""
    out = dict(values)
    if JSON_KEYS_ENTRY in out:
        try:
            keys = json.loads(out.pop(JSON_KEYS_ENTRY))
            if not isinstance(keys, list):
                raise ValueError("not a list")
            for k in keys:
                out[k] = json.loads(out[k])
        except (ValueError, TypeError, KeyError, RecursionError) as e:
            raise FormatError(None, f"metadata JSON values do not decode ({e})") from None
    return out


# --- MCAP records ---------------------------------------------------------------------------

class _ExactStream(ReadDataStream):
    """A ReadDataStream that raises on a short read (the library returns what is there)."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def opname(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode 0x{opcode:02x}"


def iter_records(buf, start: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """Walks records ``opcode u8, length u64, body`` in ``buf[start:end]``.

    Yields:
        ``(offset, opcode, body_start, body_end)``.

    Raises:
        FormatError: a record header or body that runs past ``end``.
    """
    pos = start
    while pos < end:
        if end - pos < 9:
            raise FormatError(pos, f"record header cut off ({end - pos} of 9 bytes)")
        op, length = REC_HEADER.unpack_from(buf, pos)
        body = pos + 9
        if length > end - body:
            raise FormatError(pos, f"{opname(op)} record of {length} bytes runs past the end "
                                   f"({end - body} bytes left)")
        yield pos, op, body, body + length
        pos = body + length


def parse(record_type, buf, offset: int, body: int, body_end: int):
    """``record_type.read`` (mcap.records) on one record body; any failure -> FormatError."""
    stream = _ExactStream(io.BytesIO(bytes(buf[body:body_end])))
    try:
        return record_type.read(stream)
    except Exception as e:  # struct.error, UnicodeDecodeError, EndOfFile, ...
        why = "cut off" if isinstance(e, EndOfFile) else f"{type(e).__name__}: {e}"
        raise FormatError(offset, f"{record_type.__name__} record does not parse ({why})") from None


def attachment_crc_ok(buf, body: int, body_end: int) -> bool:
    """The attachment record's own CRC (over its body without the CRC); 0 means unset."""
    if body_end - body < 4:
        return False
    (crc,) = struct.unpack_from("<I", buf, body_end - 4)
    return crc == 0 or crc == zlib.crc32(memoryview(buf)[body:body_end - 4])


def chunk_data(chunk: Chunk, offset: int) -> bytes:
    """A chunk's records, decompressed, its size and CRC checked.

    Raises:
        FormatError: unknown compression, data that does not decompress, wrong size or CRC.
    """
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise FormatError(offset, f"chunk claims {chunk.uncompressed_size} bytes uncompressed (limit "
                                  f"{MAX_CHUNK_BYTES}): damaged")
    try:
        if chunk.compression == "zstd":
            import zstandard
            if zstandard.frame_content_size(chunk.data) not in (chunk.uncompressed_size, -1):
                raise FormatError(offset, "chunk's zstd frame size disagrees with its header")
            raw = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame
            raw = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            raw = chunk.data
        else:
            raise FormatError(offset, f"chunk compression {chunk.compression!r} is not supported")
    except FormatError:
        raise
    except Exception as e:
        raise FormatError(offset, f"chunk does not decompress ({type(e).__name__}: {e})") from None
    if len(raw) != chunk.uncompressed_size:
        raise FormatError(offset, f"chunk decompresses to {len(raw)} bytes, its header says "
                                  f"{chunk.uncompressed_size}")
    if chunk.uncompressed_crc != 0:
        crc = zlib.crc32(raw)
        if crc != chunk.uncompressed_crc:
            raise FormatError(offset, f"chunk CRC mismatch (stored 0x{chunk.uncompressed_crc:08x}, "
                                      f"computed 0x{crc:08x})")
    return raw


__all__ = [
    "ChannelFormat", "FormatError", "open_mcap_writer", "log_times", "channel_schema",
    "fields_from_schema", "event_schema", "encode_event", "decode_event", "encode_metadata",
    "decode_metadata", "iter_records", "parse", "attachment_crc_ok", "chunk_data", "opname",
]

"""The log reader (el_harness.log.reader): salvage of finished and cut logs, damage -> LogError,
channel selection, the summary alone."""

from __future__ import annotations

import io
import json
import math
import zlib

import numpy as np
import pytest
from hypothesis import given
from mcap.reader import make_reader

import el_harness.log.format as logformat
from el_harness.errors import HarnessError, LogError
from el_harness.log.format import ChannelFormat, open_mcap_writer
from el_harness.log import RunLogWriter, read_log, read_summary, recover
from log_helpers import CHANNELS, assert_prefix, small_log, same_data  # noqa: F401 (a fixture)


def test_recover_keeps_a_finished_log_whole(tmp_path, small_log):
    path, _, original = small_log
    out = tmp_path / "again.mcap"
    kept = recover(path, out).kept
    assert kept == original.message_counts
    data = read_log(out)
    assert data.metadata.pop("salvage")["ended"]
    data.metadata["run"].pop("recorded_status")  # the small log's run record promises no counts
    assert data.metadata["run"].pop("status") == "salvaged"
    assert same_data(data, original)


def test_recover_every_truncation_keeps_a_prefix(tmp_path, small_log):
    path, raw, original = small_log
    rng = np.random.default_rng(3)
    cuts = sorted({*range(0, 64), *rng.integers(64, len(raw), 60).tolist()})
    bad = tmp_path / "cut.mcap.partial"
    out = tmp_path / "cut.mcap"
    header_end = 8 + 9 + int.from_bytes(raw[9:17], "little")
    recovered_any = False
    for cut in cuts:
        bad.write_bytes(raw[:cut])
        try:
            kept = recover(bad, out, force=True).kept
        except LogError:
            assert cut < header_end, cut  # only a file without its whole header has nothing to keep
            continue
        data = read_log(out)
        assert kept == data.message_counts
        lengths = assert_prefix(data, n_max=300, require_all=False)
        recovered_any |= len(lengths) == len(CHANNELS) and min(lengths.values()) > 0
        assert set(data.metadata) <= {"run", "salvage"} and set(data.attachments) <= {"model.xml"}
    assert recovered_any


# --- damage ---------------------------------------------------------------------------------

def test_truncation_at_many_offsets_raises_log_error(tmp_path, small_log):
    _, raw, _ = small_log
    rng = np.random.default_rng(4)
    cuts = sorted({*range(0, 80), *range(len(raw) - 120, len(raw)), *rng.integers(0, len(raw), 150).tolist()})
    bad = tmp_path / "bad.mcap"
    for cut in cuts:
        bad.write_bytes(raw[:cut])
        with pytest.raises(LogError) as e:
            read_log(bad)
        assert str(bad) in str(e.value)
        with pytest.raises(LogError):
            read_summary(bad)


def test_bit_flips_raise_log_error_or_read_exactly(tmp_path, small_log):
    _, raw, original = small_log
    rng = np.random.default_rng(5)
    bad = tmp_path / "flip.mcap"
    raised = 0
    for i in range(300):
        buf = bytearray(raw)
        if i % 10 == 9:  # a run of garbage bytes
            a = int(rng.integers(0, len(buf) - 16))
            buf[a:a + 16] = rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
        else:
            pos = int(rng.integers(0, len(buf)))
            buf[pos] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(buf))
        try:
            data = read_log(bad)
        except LogError as e:
            assert str(bad) in str(e)
            raised += 1
            continue
        assert same_data(data, original), f"case {i}: damage read back silently as different data"
    assert raised >= 290  # every byte is CRC-covered: flips are found, not shrugged off


def with_statistics_changed(raw: bytes, change) -> bytes:
    """The file with its Statistics record edited by ``change(body: bytearray)`` and the summary
    CRC recomputed: every CRC valid, the summary no longer describing the data section."""
    with io.BytesIO(raw) as f:
        summary = make_reader(f).get_summary()
    footer = len(raw) - 8 - 29
    summary_start = int.from_bytes(raw[footer + 9:footer + 17], "little")
    buf = bytearray(raw)
    pos = summary_start
    while buf[pos] != 0x0B:  # walk the summary records to Statistics
        pos += 9 + int.from_bytes(buf[pos + 1:pos + 9], "little")
    body = buf[pos + 9:pos + 9 + int.from_bytes(buf[pos + 1:pos + 9], "little")]
    change(body)
    buf[pos + 9:pos + 9 + len(body)] = body
    buf[footer + 25:footer + 29] = zlib.crc32(bytes(buf[summary_start:footer + 25])).to_bytes(4, "little")
    assert summary.statistics is not None
    return bytes(buf)


@pytest.mark.parametrize("field, offset, size", [("message_count", 0, 8), ("chunk_count", 22, 4),
                                                 ("metadata_count", 18, 4), ("message_end_time", 34, 8),
                                                 ("per-channel count", 46 + 2, 8)])
def test_summary_that_disagrees_with_the_data_raises(tmp_path, small_log, field, offset, size):
    """A file whose CRCs all pass but whose data section is shorter than its summary says (a
    chunk lost before the summary was written, a writer bug): never a silent short read."""
    _, raw, _ = small_log

    def bump(body):
        value = int.from_bytes(body[offset:offset + size], "little") + 1
        body[offset:offset + size] = value.to_bytes(size, "little")

    bad = tmp_path / "lies.mcap"
    bad.write_bytes(with_statistics_changed(raw, bump))
    with pytest.raises(LogError, match="the summary says"):
        read_log(bad)


def test_not_an_mcap_raises_log_error(tmp_path):
    cases = {"empty.mcap": b"", "text.mcap": b"hello, world\n" * 10, "json.mcap": b'{"t": 1}',
             "magic.mcap": logformat.MAGIC, "random.mcap": np.random.default_rng(6).bytes(4096)}
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        for fn in (read_log, read_summary, recover):
            args = (p, tmp_path / "out.mcap") if fn is recover else (p,)
            with pytest.raises(LogError) as e:
                fn(*args)
            assert str(p) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(LogError, match="empty file"):
        read_log(tmp_path / "empty.mcap")
    with pytest.raises(LogError, match="not an MCAP"):
        read_log(tmp_path / "text.mcap")
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "missing.mcap")
    assert issubclass(LogError, HarnessError)


def crafted(path, payloads, log_times=None, fields=None, topic="/state"):
    """A well-formed, CRC-valid MCAP with this format's schema but the given message bytes."""
    fields = fields or {"q": 2}
    fmt = ChannelFormat(topic, fields)
    with open(path, "wb") as f:
        w = open_mcap_writer(f)
        w.start("", logformat.LIBRARY)
        cid = w.register_channel(topic, "json", w.register_schema(fmt.schema_name, "jsonschema", fmt.schema))
        for i, p in enumerate(payloads):
            lt = log_times[i] if log_times else i * 1_000_000
            w.add_message(cid, lt, p, lt)
        w.finish()
    return path


@pytest.mark.parametrize("payload, why", [
    (b"not json", "not valid JSON"),
    (b'{"t":0.001,"q":[1.0,2.0]', "not valid JSON"),
    (b'{"t":0.001}', "keys"),
    (b'{"t":0.001,"q":[1.0,2.0],"x":1}', "keys"),
    (b'[0.001,1.0,2.0]', "keys"),
    (b'{"t":0.001,"q":[1.0,2.0,3.0]}', "list of 2 numbers"),
    (b'{"t":0.001,"q":[1.0,"2.0"]}', "not a number"),
    (b'{"t":0.001,"q":[1.0,true]}', "not a number"),
    (b'{"t":0.001,"q":[1.0,[2.0]]}', "list of 2 numbers|not a number"),
    (b'{"t":0.001,"q":{"a":1}}', "list of 2 numbers"),
    (b'{"t":"0.001","q":[1.0,2.0]}', "not a number"),
    (b'{"t":0.002,"q":[1.0,2.0]}', "log_time"),
    (b'\xff\xfe{"t":0.001}', "not valid JSON"),
    (b'{"t":0.001,"q":[1.0,2.0]},{"t":0.001,"q":[1.0,2.0]}', "not valid JSON"),
])
def test_garbage_json_raises_log_error(tmp_path, payload, why):
    good = b'{"t":0.0,"q":[1.0,2.0]}'
    path = crafted(tmp_path / "g.mcap", [good, payload, good.replace(b"0.0", b"0.002", 1)])
    with pytest.raises(LogError, match=why) as e:
        read_log(path)
    assert "/state" in str(e.value) and "message 1" in str(e.value)


def test_crafted_good_file_reads(tmp_path):
    """The crafted helper is sound: with good payloads the same file reads (so the cases above
    fail for their payload), null reads as NaN and ints as floats."""
    path = crafted(tmp_path / "g.mcap", [b'{"t":0.0,"q":[1,null]}', b'{"t": 0.001, "q": [2.5, -1e999]}'])
    q = read_log(path).channels["/state"]["q"]
    assert np.array_equal(q, [[1.0, np.nan], [2.5, -np.inf]], equal_nan=True)


def test_missing_channel_and_channel_selection(tmp_path, small_log):
    path, _, original = small_log
    with pytest.raises(LogError, match=r"no channel /nope, /other in the log"):
        read_log(path, channels=["/state", "/nope", "/other"])
    data = read_log(path, channels=["/tracking"])
    assert list(data.channels) == ["/tracking"]
    assert np.array_equal(data.channels["/tracking"]["e"], original.channels["/tracking"]["e"])
    assert data.message_counts == original.message_counts and len(data.events) == 2


def test_read_summary_reads_no_chunk(tmp_path, small_log):
    path, raw, original = small_log
    s = read_summary(path)
    assert s["message_count"] == sum(original.message_counts.values())
    assert {k: v["messages"] for k, v in s["channels"].items()} == original.message_counts
    assert {k: v["fields"] for k, v in s["channels"].items() if k != "/events"} == CHANNELS
    assert s["start_time"] == 0.0 and s["end_time"] == 0.299
    assert s["metadata"] == original.metadata and s["attachments"]["model.xml"]["size"] == 21
    # Damage a chunk's compressed bytes: read_log must see it, read_summary never reads it.
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    buf = bytearray(raw)
    buf[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(buf))
    assert read_summary(bad) == {**s, "path": str(bad)}
    with pytest.raises(LogError, match="CRC mismatch"):
        read_log(bad)


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(LogError, match="must end in .mcap"):
        RunLogWriter(tmp_path / "x.log")
    with pytest.raises(LogError, match="flush_interval"):
        RunLogWriter(tmp_path / "x.mcap", flush_interval=0)
    with pytest.raises(LogError, match="compression"):
        RunLogWriter(tmp_path / "x.mcap", compression="gzip")
    with RunLogWriter(tmp_path / "x.mcap") as w:
        for topic in ("state", "/events", "/a b"):
            with pytest.raises(LogError, match="bad channel topic"):
                w.add_channel(topic, {"q": 2})
        for fields in ({"t": 1}, {"q": 0}, {"q": 1.5}, {"1q": 1}):
            with pytest.raises(LogError):
                w.add_channel("/state", fields)
        w.add_channel("/state", {"q": 2})
        with pytest.raises(LogError, match="already declared"):
            w.add_channel("/state", {"q": 2})
        with pytest.raises(LogError, match="no channel '/nope'"):
            w.write("/nope", [0.0], q=[[0.0, 0.0]])
        bad_blocks = [dict(t=[0.0], q=[[0.0, 0.0, 0.0]]), dict(t=[0.0]), dict(t=[0.0], q=[[0, 0]], x=[[0]]),
                      dict(t=[[0.0]], q=[[0.0, 0.0]]), dict(t=[-1e-3], q=[[0.0, 0.0]]),
                      dict(t=[math.nan], q=[[0.0, 0.0]]), dict(t=[0.0], q=[["a", 0.0]])]
        for block in bad_blocks:
            with pytest.raises(LogError, match="bad block"):
                w.write("/state", **block)
        with pytest.raises(LogError, match="level"):
            w.event(0.0, "LOUD", "x", "y")
        with pytest.raises(LogError, match="event time"):
            w.event(-1.0, "INFO", "x", "y")
        w.metadata("run", {"a": 1})
        with pytest.raises(LogError, match="already written"):
            w.metadata("run", {"a": 2})
        with pytest.raises(LogError, match="reserved"):
            w.metadata("other", {"__json__": "x"})
        with pytest.raises(LogError, match="JSON"):
            w.metadata("other", {"a": object()})
        with pytest.raises(LogError, match="bytes"):
            w.attachment("a", "text/plain", "not bytes")
    assert read_log(tmp_path / "x.mcap").metadata == {"run": {"a": 1}}

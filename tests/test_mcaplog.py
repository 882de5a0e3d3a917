"""Run logs (el_harness.log): exact round trip, Foxglove schemas, crash salvage, damage -> LogError."""

from __future__ import annotations

import errno
import io
import json
import math
import os
import signal as signals
import subprocess
import sys
import textwrap
import threading
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import NonSeekingReader, make_reader

import el_harness.log.format as logformat
import el_harness.log.writer as logwriter
from conftest import ROOT
from el_harness.errors import HarnessError, LogError
from el_harness.log.format import ChannelFormat, open_mcap_writer
from el_harness.log import RunLogWriter, read_log, read_summary, recover

CHANNELS = {
    "/state": {"q": 2, "qvel": 2},
    "/reference": {"qd": 2, "qd_dot": 2, "qd_ddot": 2},
    "/tracking": {"e": 2, "edot": 2, "rho": 1, "margin": 2},
    "/control": {"u": 2, "tau": 2, "disturbance": 2},
    "/internals": {"S": 2, "xi": 2, "theta_hat": 1},
}
DT = 1e-3

# Deterministic data as a function of t, shared with the crash test's child process.
SIGNAL_SRC = textwrap.dedent("""
    import numpy as np
    def signal(topic, fields, t):
        out = {}
        for j, (k, w) in enumerate(fields.items()):
            cols = [np.sin((j + 1) * t + 0.37 * c + len(topic)) * 10.0 ** (3 * c - 2) for c in range(w)]
            out[k] = np.stack(cols, axis=1)
        return out
""")
exec(SIGNAL_SRC)


def write_run(path, n=3000, block=100, flush_interval=0.5, channels=CHANNELS, extra=None):
    """A log of n samples per channel at 1 kHz in blocks, plus metadata, events, an attachment."""
    t_all = np.arange(n) * DT
    with RunLogWriter(path, flush_interval=flush_interval) as w:
        for topic, f in channels.items():
            w.add_channel(topic, f)
        w.metadata("run", {"model": "two_link_arm", "dt": DT, "seed": 7})
        w.event(0.0, "INFO", "runner", "start")
        for a in range(0, n, block):
            t = t_all[a:a + block]
            for topic, f in channels.items():
                w.write(topic, t, **signal(topic, f, t))
        w.event(t_all[-1], "WARNING", "runner", "done")
        w.attachment("model.xml", "application/xml", b"<mujoco model='x'/>\x00\xff")
        if extra:
            extra(w)
    return t_all


def assert_prefix(data, n_max=None, require_all=True):
    """Every data channel holds samples 0..n-1 exactly as written (no gap, no change)."""
    lengths = {}
    if require_all:
        assert set(data.channels) == set(CHANNELS)
    for topic, f in CHANNELS.items():
        if topic not in data.channels:
            continue
        arrays = data.channels[topic]
        n = arrays["t"].shape[0]
        assert np.array_equal(arrays["t"], np.arange(n) * DT), topic
        for k, v in signal(topic, f, arrays["t"]).items():
            assert np.array_equal(arrays[k], v), (topic, k)
        lengths[topic] = n
        if n_max is not None:
            assert n <= n_max
    return lengths


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A finished log small enough to damage a few hundred times (several chunks)."""
    path = tmp_path_factory.mktemp("small") / "small.mcap"
    write_run(path, n=300, block=50, flush_interval=0.1)
    return path, path.read_bytes(), read_log(path)


def same_data(a, b) -> bool:
    if a.message_counts != b.message_counts or a.metadata != b.metadata or a.attachments != b.attachments:
        return False
    if a.events != b.events or a.channels.keys() != b.channels.keys():
        return False
    return all(np.array_equal(a.channels[t][k], b.channels[t][k], equal_nan=True)
               for t in a.channels for k in a.channels[t])


# --- round trip -----------------------------------------------------------------------------

def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "run.mcap"
    special = np.array([0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, 1e-300,
                        0.1, 1 / 3, np.nan, np.inf, -np.inf, 123456789.123456789, -1e16, 2.0**53 + 1])
    n = 1200
    t = np.arange(n) * DT
    q = rng.standard_normal((n, 2)) * np.exp(rng.uniform(-300, 300, (n, 2)))
    q[:special.size, 0] = special
    qvel = rng.standard_normal((n, 2))
    rho = np.exp(-t)[:, None]
    record = {"model": "two_link_arm", "dt": DT, "n": np.int64(3), "gains": np.array([1.5, 2.0]),
              "nested": {"a": [1, None, "x"], "b": True}, "empty": "", "unicode": "ρ ± ε"}
    blob = bytes(range(256)) * 5
    with RunLogWriter(path, flush_interval=0.25) as w:
        w.add_channel("/state", {"q": 2, "qvel": 2})
        w.add_channel("/tracking", {"rho": 1})
        w.metadata("run", record)
        w.metadata("result", {"status": "ok"})
        w.event(0.0, "debug", "runner", "start ✓")
        for a, b in [(0, 1), (1, 250), (250, 251), (251, 1000), (1000, n)]:  # uneven blocks, 1 sample too
            w.write("/state", t[a:b], q=q[a:b], qvel=qvel[a:b])
            w.write("/tracking", t[a:b], rho=rho[a:b])
        w.write("/state", t[:0], q=q[:0], qvel=qvel[:0])  # empty block: nothing
        w.add_channel("/residual", {"r": 2})  # declared late, after flushes; never written
        w.attachment("blob.bin", "application/octet-stream", blob)
        w.event(t[-1], "FATAL", "runner", "end")
    data = read_log(path)
    assert np.array_equal(data.channels["/state"]["t"], t)
    assert np.array_equal(data.channels["/state"]["q"], q, equal_nan=True)
    assert np.array_equal(np.signbit(data.channels["/state"]["q"]), np.signbit(q))  # -0.0, -inf kept
    assert np.array_equal(data.channels["/state"]["qvel"], qvel)
    assert np.array_equal(data.channels["/tracking"]["rho"], rho)
    assert data.channels["/residual"]["r"].shape == (0, 2)
    assert data.message_counts == {"/events": 2, "/state": n, "/tracking": n, "/residual": 0}
    expected = json.loads(json.dumps({**record, "n": 3, "gains": [1.5, 2.0]}))
    assert data.metadata == {"run": expected, "result": {"status": "ok"}}
    assert data.attachments == {"blob.bin": blob}
    assert [(e["level"], e["message"], e["t"]) for e in data.events] == [(1, "start ✓", 0.0), (5, "end", t[-1])]
    assert data.events[1]["timestamp"] == {"sec": 1, "nsec": 199000000}
    assert data.events[0]["file"] == "test_mcaplog.py" and data.events[0]["line"] > 0
    assert data.fields == {"/state": {"q": 2, "qvel": 2}, "/tracking": {"rho": 1}, "/residual": {"r": 2}}


@settings(max_examples=150, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 30), st.just(4)),
                  elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_encoding_round_trips_any_float64(block):
    fmt = ChannelFormat("/x", {"a": 1, "b": 2})
    payloads = fmt.encode(block)
    for p in payloads:
        json.loads(p.decode("ascii"), parse_constant=lambda c: pytest.fail(f"non-JSON token {c}"))
    back = fmt.decode(payloads)
    got = np.column_stack([back["t"], back["a"], back["b"]])
    assert np.array_equal(got, block, equal_nan=True)
    assert np.array_equal(np.signbit(got[~np.isnan(got)]), np.signbit(block[~np.isnan(block)]))


def test_mcap_library_reads_the_same_messages(tmp_path):
    path = tmp_path / "run.mcap"
    t_all = write_run(path, n=500)
    with open(path, "rb") as f:  # the linear reader checks chunk and data-section CRCs
        msgs = [(ch.topic, json.loads(m.data), m.log_time)
                for _, ch, m in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)]
    state = [(d, lt) for topic, d, lt in msgs if topic == "/state"]
    assert [d["t"] for d, _ in state] == t_all.tolist()
    assert [lt for _, lt in state] == [int(round(x * 1e9)) for x in t_all]
    assert np.array_equal(np.array([d["q"] for d, _ in state]), signal("/state", CHANNELS["/state"], t_all)["q"])
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.message_count == 5 * 500 + 2
        assert [m.name for m in reader.iter_metadata()] == ["run"]
        assert [a.name for a in reader.iter_attachments()] == ["model.xml"]


def test_bulk_append_is_byte_identical_to_add_message(tmp_path, monkeypatch):
    assert logwriter._FAST_APPEND, "mcap is pinned to 1.6.0, the version the bulk path copies"
    monkeypatch.setattr(logformat, "CHUNK_SIZE", 5000)  # chunks also close inside a block
    fast, slow = tmp_path / "fast.mcap", tmp_path / "slow.mcap"
    write_run(fast, n=700, block=70, flush_interval=0.25)
    monkeypatch.setattr(logwriter, "_FAST_APPEND", False)
    write_run(slow, n=700, block=70, flush_interval=0.25)
    assert read_summary(fast)["chunk_count"] > 2 * 3
    assert fast.read_bytes() == slow.read_bytes()


# --- Foxglove rules ---------------------------------------------------------------------------

def foxglove_fields(schema: dict, path="") -> None:
    """Mirrors Foxglove's JSON-schema parser (mcap-support parseJsonSchema): raises on what it rejects."""
    assert schema["type"] == "object", path
    for name, field in schema["properties"].items():
        if "oneOf" in field:
            assert all(isinstance(alt["const"], (int, float)) for alt in field["oneOf"])
            continue
        assert field["type"] in ("boolean", "string", "number", "integer", "object", "array"), (path, name)
        if field["type"] == "object":
            foxglove_fields(field, f"{path}.{name}")
        if field["type"] == "array":
            assert field["items"]["type"] in ("number", "integer"), (path, name)  # flat numeric: plottable


def no_ref(node) -> bool:
    if isinstance(node, dict):
        return "$ref" not in node and all(no_ref(v) for v in node.values())
    if isinstance(node, list):
        return all(no_ref(v) for v in node)
    return True


def test_schemas_follow_foxglove_rules(tmp_path):
    path = tmp_path / "run.mcap"
    write_run(path, n=50)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id] for c in summary.channels}
    assert set(schemas) == {*CHANNELS, "/events"}
    for topic, s in schemas.items():
        assert s.encoding == "jsonschema"
        schema = json.loads(s.data)
        assert no_ref(schema)
        foxglove_fields(schema)
        if topic == "/events":
            continue
        props = schema["properties"]
        assert props["t"] == {"type": "number", "description": props["t"]["description"]}
        assert {k: (p["type"], p["items"], p["minItems"], p["maxItems"]) for k, p in props.items() if k != "t"} == \
               {k: ("array", {"type": "number"}, w, w) for k, w in CHANNELS[topic].items()}
    log = json.loads(schemas["/events"].data)
    assert schemas["/events"].name == "foxglove.Log"
    props = log["properties"]
    assert props["timestamp"]["properties"].keys() == {"sec", "nsec"}
    assert [a["const"] for a in props["level"]["oneOf"]] == [0, 1, 2, 3, 4, 5]
    assert {k: props[k]["type"] for k in ("message", "name", "file", "line", "t")} == \
           {"message": "string", "name": "string", "file": "string", "line": "integer", "t": "number"}
    ev = read_log(path).events[1]
    assert set(ev) == set(props) == set(log["required"])
    assert isinstance(ev["timestamp"]["sec"], int) and 0 <= ev["timestamp"]["nsec"] < 10**9


# --- naming, crash, salvage -----------------------------------------------------------------

def test_partial_name_while_writing(tmp_path):
    path = tmp_path / "x.mcap"
    w = RunLogWriter(path)
    w.add_channel("/state", CHANNELS["/state"])
    assert (tmp_path / "x.mcap.partial").exists() and not path.exists()
    assert w.close() == path and w.close() == path  # idempotent
    assert path.exists() and not (tmp_path / "x.mcap.partial").exists()
    with pytest.raises(LogError, match="closed"):
        w.event(0.0, "INFO", "x", "after close")
    # An exception inside `with` still finishes the file under its final name.
    path2 = tmp_path / "y.mcap"
    with pytest.raises(ZeroDivisionError):
        with RunLogWriter(path2) as w:
            w.add_channel("/state", CHANNELS["/state"])
            w.write("/state", [0.0], q=[[1.0, 2.0]], qvel=[[3.0, 4.0]])
            1 / 0
    assert read_log(path2).message_counts["/state"] == 1


def test_flush_windows_put_data_on_disk(tmp_path):
    """Samples of a finished flush window are on disk (recoverable) while the writer is open."""
    path = tmp_path / "run.mcap"
    w = RunLogWriter(path, flush_interval=0.5)
    for topic, f in CHANNELS.items():
        w.add_channel(topic, f)
    t_all = np.arange(2000) * DT
    kept = []
    for a in range(0, 2000, 100):
        t = t_all[a:a + 100]
        for topic, f in CHANNELS.items():
            w.write(topic, t, **signal(topic, f, t))
        kept.append(recover(w.partial_path, tmp_path / "rec.mcap", force=True).kept.get("/state", 0))
    # The first sample of each 0.5 s window flushed all earlier windows: 500 samples each.
    assert kept == [500 * (a // 500) for a in range(0, 2000, 100)]
    assert_prefix(read_log(tmp_path / "rec.mcap"))
    w.close()


CHILD = SIGNAL_SRC + textwrap.dedent("""
    import pathlib, sys, time
    from el_harness.log.writer import RunLogWriter
    CHANNELS = {channels!r}
    w = RunLogWriter(pathlib.Path(sys.argv[1]), flush_interval=0.5)
    for topic, f in CHANNELS.items():
        w.add_channel(topic, f)
    w.metadata("run", {{"child": True}})
    k = 0
    while True:
        t = np.arange(50 * k, 50 * (k + 1)) * 1e-3
        for topic, f in CHANNELS.items():
            w.write(topic, t, **signal(topic, f, t))
        print(repr(float(t[-1])), flush=True)
        time.sleep(0.004)
        k += 1
""").format(channels=CHANNELS)


def test_sigkill_mid_run_loses_at_most_one_flush_interval(tmp_path):
    path = tmp_path / "crash.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(60, child.kill)
    watchdog.start()
    try:
        reported = -1.0
        for line in child.stdout:
            reported = float(line)
            if reported >= 1.7:
                break
        child.send_signal(signals.SIGKILL)
        child.wait(timeout=30)
    finally:
        watchdog.cancel()
        if child.poll() is None:
            child.kill()
    assert reported >= 1.7, child.stderr.read()
    assert child.returncode == -signals.SIGKILL
    partial = tmp_path / "crash.mcap.partial"
    assert partial.exists() and not path.exists()
    with pytest.raises(LogError, match="truncated or unfinished"):
        read_log(partial)
    kept = recover(partial, path).kept
    data = read_log(path)
    lengths = assert_prefix(data)  # exactly the first samples, as the child wrote them
    assert kept == data.message_counts and kept["/events"] == 0
    salvage = data.metadata.pop("salvage")
    assert not salvage["ended"] and salvage["promised"] is None  # a run record without counts promises nothing
    assert data.metadata == {"run": {"child": True, "status": "salvaged", "recorded_status": None}}
    for topic, n in lengths.items():
        last = (n - 1) * DT
        assert last >= reported - 0.5 - DT, (topic, last, reported)  # lost at most one flush window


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


# --- disk full --------------------------------------------------------------------------------

def fill_until_error(w, limit_blocks=100000):
    """Writes 100-sample blocks of every channel until the writer raises; returns the error."""
    for k in range(limit_blocks):
        t = np.arange(100 * k, 100 * (k + 1)) * DT
        try:
            for topic, f in CHANNELS.items():
                w.write(topic, t, **signal(topic, f, t))
        except LogError as e:
            return e
    pytest.fail("the disk never filled")


def check_full_then_salvage(w, err, out):
    assert str(w.partial_path) in str(err) and "No space left on device" in str(err)
    assert "\n" not in str(err)
    with pytest.raises(LogError, match="No space left"):  # nothing is written after the error
        w.event(0.0, "INFO", "x", "y")
    with pytest.raises(LogError, match="No space left"):
        w.close()
    assert w.partial_path.exists() and not w.path.exists()
    kept = recover(w.partial_path, out).kept
    lengths = assert_prefix(read_log(out))
    assert min(lengths.values()) > 0 and kept["/state"] == lengths["/state"]


def test_dev_full_raises_log_error(tmp_path):
    (tmp_path / "x.mcap.partial").symlink_to("/dev/full")
    with pytest.raises(LogError, match=r"x\.mcap\.partial: cannot write the log: No space left on device"):
        RunLogWriter(tmp_path / "x.mcap")


def test_disk_full_simulated_keeps_partial_salvageable(tmp_path, monkeypatch):
    """ENOSPC after a byte budget (the kernel's behaviour: a short write, then the error);
    runs everywhere, unlike the tmpfs test below."""
    budget = [60_000]

    def short_write(fd, data):
        if budget[0] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = os.write(fd, data[:budget[0]])
        budget[0] -= n
        return n

    monkeypatch.setattr(logwriter, "_os_write", short_write)
    w = RunLogWriter(tmp_path / "full.mcap", flush_interval=0.05)
    for topic, f in CHANNELS.items():
        w.add_channel(topic, f)
    err = fill_until_error(w)
    assert w.partial_path.stat().st_size == 60_000
    check_full_then_salvage(w, err, tmp_path / "saved.mcap")


def test_disk_full_on_a_small_tmpfs(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root); the simulated test covers ENOSPC")
    try:
        w = RunLogWriter(mnt / "full.mcap", flush_interval=0.05)
        for topic, f in CHANNELS.items():
            w.add_channel(topic, f)
        err = fill_until_error(w)
        check_full_then_salvage(w, err, tmp_path / "saved.mcap")
        del w
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)

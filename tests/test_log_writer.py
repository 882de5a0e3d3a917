"""The log writer (el_harness.log.writer): exact round trip, crash safety (partial name, flush
windows, SIGKILL), bad input and a full disk -> LogError."""

from __future__ import annotations

import errno
import json
import os
import signal as signals
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import el_harness.log.format as logformat
import el_harness.log.writer as logwriter
from conftest import ROOT
from el_harness.errors import LogError
from el_harness.log import RunLogWriter, read_log, read_summary, recover
from log_helpers import CHANNELS, DT, SIGNAL_SRC, signal, write_run, assert_prefix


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
    assert data.events[0]["file"] == "test_log_writer.py" and data.events[0]["line"] > 0
    assert data.fields == {"/state": {"q": 2, "qvel": 2}, "/tracking": {"rho": 1}, "/residual": {"r": 2}}


def test_bulk_append_is_byte_identical_to_add_message(tmp_path, monkeypatch):
    assert logwriter.FAST_APPEND, "mcap is pinned to 1.6.0, the version the bulk path copies"
    monkeypatch.setattr(logformat, "CHUNK_SIZE", 5000)  # chunks also close inside a block
    fast, slow = tmp_path / "fast.mcap", tmp_path / "slow.mcap"
    write_run(fast, n=700, block=70, flush_interval=0.25)
    monkeypatch.setattr(logwriter, "FAST_APPEND", False)
    write_run(slow, n=700, block=70, flush_interval=0.25)
    assert read_summary(fast)["chunk_count"] > 2 * 3
    assert fast.read_bytes() == slow.read_bytes()


def test_write_block_is_write_with_the_block_laid_out(tmp_path):
    """``write_block`` (the runner's path) writes the bytes ``write`` does from the same values,
    chunks closing inside blocks included, and refuses what ``write`` refuses."""
    rng = np.random.default_rng(3)
    n = 1500
    t = np.arange(n) * DT
    q, qvel = rng.standard_normal((n, 2)), rng.standard_normal((n, 2)) * 1e-300
    q[5, 1], qvel[7, 0] = np.nan, -np.inf
    paths = {}
    for how in ("write", "write_block"):
        paths[how] = tmp_path / f"{how}.mcap"
        with RunLogWriter(paths[how], flush_interval=0.25) as w:
            w.add_channel("/state", {"q": 2, "qvel": 2})
            for a in range(0, n, 160):
                b = a + 160
                if how == "write":
                    w.write("/state", t[a:b], q=q[a:b], qvel=qvel[a:b])
                else:
                    w.write_block("/state", np.column_stack([t[a:b], q[a:b], qvel[a:b]]))
    assert read_summary(paths["write"])["chunk_count"] > 3
    assert paths["write"].read_bytes() == paths["write_block"].read_bytes()
    with RunLogWriter(tmp_path / "bad.mcap") as w:
        w.add_channel("/state", {"q": 2})
        for bad in ([[0.0, 1.0]], [0.0, 1.0, 2.0], [[-1.0, 0.0, 0.0]], [[np.nan, 0.0, 0.0]], [["a", 0.0, 0.0]]):
            with pytest.raises(LogError, match="bad block"):
                w.write_block("/state", bad)
        with pytest.raises(LogError, match="no channel"):
            w.write_block("/nope", [[0.0, 0.0, 0.0]])


def _chunks(path):
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        return [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]


def test_chunks_are_compressed_at_the_chosen_zstd_level(tmp_path):
    """mcap has no level setting: the level reaches the file through ``format._ZstdAtLevel``.
    Each chunk's bytes are zstd of its content at ``ZSTD_LEVEL`` (deterministic for one
    zstandard build), not at the library default, which gives other bytes on this data
    (the check can fail)."""
    import zstandard

    path = tmp_path / "run.mcap"
    write_run(path, n=2000, block=100)
    chunks = _chunks(path)
    assert chunks and all(c.compression == "zstd" for c in chunks)
    for c in chunks:
        content = zstandard.decompress(c.data, max_output_size=c.uncompressed_size)
        assert c.data == zstandard.compress(content, level=logformat.ZSTD_LEVEL)
    assert any(c.data != zstandard.compress(zstandard.decompress(c.data, max_output_size=c.uncompressed_size), level=3)
               for c in chunks)
    assert_prefix(read_log(path))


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

    monkeypatch.setattr(logwriter, "os_write", short_write)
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

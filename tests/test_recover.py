"""harness recover: never replaces or deletes what it did not write; says what a salvage lacks."""

import os
import stat
import struct

import pytest
from mcap.opcode import Opcode

import el_harness.safeout as safeout
import tamper
from conftest import run_cli
from el_harness import replay
from el_harness.errors import InputError
from el_harness.log.format import iter_records
from el_harness.log import read_log, recover

DT = 1e-3
TOPICS = {"/state": {"q": 2}, "/control": {"u": 2}}


def write_log(path, n=600, block=20, run_record=True):
    """A finished log, 1 kHz, a flush (so a chunk) every 20 ms; a run record with its counts."""
    return tamper.synthetic_log(path, TOPICS, n, block, run_record)


def chunk_offsets(blob: bytes) -> list[int]:
    return [pos for pos, op, _, _ in iter_records(blob, 8, len(blob) - 8) if op == Opcode.CHUNK]


def with_hole(src, dst, which=0.5):
    """A copy of ``src`` with one middle chunk's compressed bytes damaged (its CRC fails)."""
    blob = bytearray(src.read_bytes())
    offs = chunk_offsets(bytes(blob))
    off = offs[int(len(offs) * which)]
    (length,) = struct.unpack_from("<Q", blob, off + 1)
    blob[off + 9 + length - 5] ^= 0xFF  # inside the records, after the chunk's own header
    dst.write_bytes(bytes(blob))
    return dst


# --- the output is never something recover did not write ------------------------------------

def test_an_existing_output_is_refused_and_untouched(tmp_path):
    src = write_log(tmp_path / "in.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[:2000])  # a prefix: a salvage much smaller than the log it would replace
    before = src.read_bytes()
    with pytest.raises(InputError, match="exists; not replaced"):
        recover(cut, src)
    assert src.read_bytes() == before
    proc = run_cli("recover", str(cut), str(src))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "--force" in proc.stderr and src.read_bytes() == before
    # --force replaces a regular file, with what was salvaged
    proc = run_cli("recover", str(cut), str(src), "--force")
    assert proc.returncode == 0, proc.stderr
    assert read_log(src).message_counts["/state"] < 600


@pytest.mark.parametrize("kind", ["directory", "symlink", "fifo", "device"])
def test_a_non_regular_output_is_refused_even_with_force(tmp_path, kind):
    src = write_log(tmp_path / "in.mcap")
    out = tmp_path / "out"
    if kind == "directory":
        out.mkdir()
    elif kind == "symlink":
        target = tmp_path / "target"
        target.write_bytes(b"keep")
        out.symlink_to(target)
    elif kind == "fifo":
        os.mkfifo(out)
    else:
        out = tmp_path / "null"
        try:
            os.mknod(out, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # /dev/null's numbers
        except PermissionError:
            out = type(out)("/dev/null")
    mode = os.lstat(out).st_mode
    for force in (False, True):
        with pytest.raises(InputError, match="not replaced"):
            recover(src, out, force=force)
        assert os.lstat(out).st_mode == mode
    if kind == "symlink":
        assert (tmp_path / "target").read_bytes() == b"keep"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_input_named_like_a_temporary_file_is_never_consumed(tmp_path):
    """IN = OUT.recover.partial (the old fixed temporary name): read, never renamed or deleted."""
    out = tmp_path / "out.mcap"
    src = tmp_path / "out.mcap.recover.partial"
    write_log(tmp_path / "w.mcap").rename(src)
    before = src.read_bytes()
    kept = recover(src, out).kept
    assert src.read_bytes() == before and kept["/state"] == 600 and read_log(out).message_counts["/state"] == 600


def test_a_failed_write_removes_only_its_own_temporary_file(tmp_path, monkeypatch):
    src = write_log(tmp_path / "w.mcap").rename(tmp_path / "out.mcap.recover.partial")
    (tmp_path / "out.mcap.partial").write_bytes(b"someone else's")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(safeout.os, "fsync", full)
    with pytest.raises(InputError, match="No space left"):
        recover(src, tmp_path / "out.mcap")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_missing_output_folder_is_one_line(tmp_path):
    src = write_log(tmp_path / "in.mcap")
    proc = run_cli("recover", str(src), str(tmp_path / "no" / "such" / "out.mcap"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "not a directory" in proc.stderr


# --- a salvage says what it lacks ---------------------------------------------------------------

def test_a_finished_log_is_recovered_complete(tmp_path):
    src = write_log(tmp_path / "in.mcap")
    sv = recover(src, tmp_path / "out.mcap")
    assert sv.data_complete and sv.ended and not sv.gaps and not sv.describe()
    data = read_log(tmp_path / "out.mcap")
    assert data.metadata["run"]["status"] == "completed" and data.metadata["salvage"]["data_complete"]


def test_a_hole_is_found_reported_and_the_status_says_salvaged(tmp_path):
    src = write_log(tmp_path / "in.mcap")
    holed = with_hole(src, tmp_path / "holed.mcap")
    out = tmp_path / "out.mcap"
    sv = recover(holed, out)
    assert not sv.data_complete and len(sv.dropped_chunks) == 1
    chunk = sv.dropped_chunks[0]
    assert set(sv.gaps) == set(TOPICS)  # the chunk held a block of both channels
    for topic, gaps in sv.gaps.items():
        (a, b, n), = gaps
        assert a < chunk["start"] <= chunk["end"] < b
        assert n == round((b - a) / DT) - 1 == 600 - sv.kept[topic]
    assert sv.missing == {t: 600 - sv.kept[t] for t in TOPICS}
    run = read_log(out).metadata["run"]
    assert run["status"] == "salvaged" and run["recorded_status"] == "completed"
    s = replay.summary(out)
    assert s["status"] == "salvaged" and s["salvaged"] and any("/state has 1 gap" in p for p in s["problems"])
    proc = run_cli("replay", str(out))
    assert proc.returncode == 0 and "salvaged, incomplete" in proc.stdout and "/state has 1 gap" in proc.stdout
    proc = run_cli("recover", str(holed), str(tmp_path / "again.mcap"))
    assert proc.returncode == 0 and "incomplete" in proc.stdout and "damaged chunk at offset" in proc.stdout


def test_a_hole_is_found_without_a_run_record(tmp_path):
    src = write_log(tmp_path / "in.mcap", run_record=False)
    sv = recover(with_hole(src, tmp_path / "holed.mcap", which=0.3), tmp_path / "out.mcap")
    assert sv.promised is None and set(sv.gaps) == set(TOPICS) and not sv.data_complete


def test_a_truncated_log_says_it_was_cut(tmp_path):
    src = write_log(tmp_path / "in.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    sv = recover(cut, tmp_path / "out.mcap")
    assert not sv.ended and "truncated" in sv.stopped and sv.promised is None and not sv.gaps
    assert any("no run record" in line for line in sv.describe())


def test_salvaging_a_salvage_keeps_what_was_lost(tmp_path):
    src = write_log(tmp_path / "in.mcap")
    first = tmp_path / "first.mcap"
    recover(with_hole(src, tmp_path / "holed.mcap"), first)
    second = tmp_path / "second.mcap"
    sv = recover(first, second)
    md = read_log(second).metadata
    assert md["run"]["status"] == "salvaged" and md["run"]["recorded_status"] == "completed"
    assert md["salvage"]["previous"]["dropped_chunks"] and sv.gaps  # the gap is still visible


def test_a_hard_link_to_the_input_is_its_input_even_with_force(tmp_path):
    """Found by the recover-outputs campaign: a hard link passed the same-path check."""
    src = write_log(tmp_path / "in.mcap")
    os.link(src, tmp_path / "link.mcap")
    ino = os.stat(tmp_path / "link.mcap").st_ino
    with pytest.raises(InputError, match="its own input"):
        recover(src, tmp_path / "link.mcap", force=True)
    assert os.stat(tmp_path / "link.mcap").st_ino == ino

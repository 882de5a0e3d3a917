"""Sweep faults (issue #14): a scheduler that never answers, stop signals, two sweeps into one
OUT, damaged table files, absurd worker counts and unusable output folders.

Each is one line and exit 2 (bad input, nothing in OUT changed) or, for a signal, exit 130/143
with every finished run's row kept and no process of the sweep left behind.
"""

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import ROOT, run_cli
from procs import live_in_session, wait_until_gone
from el_harness import cli, signals
from el_harness.sweep import execute as sweep, spec as sweepspec, table as sweeptable
from el_harness.errors import InputError

# Two runs of 5 ms (1000 steps at the scenario's 5 µs).
SPEC = """
base = "arm-nfctsm"
duration = 0.005
log_rate_hz = 1000.0
collect = ["max_abs_error", "peak_abs_u"]
plots = false
[params]
"controller.epsilon" = [0.002, 0.05]
"""
# Eight runs of 0.3 s one per task on two workers: a few seconds of work, enough to be
# signalled with some runs finished and others in flight.
LONG = SPEC.replace("duration = 0.005", "duration = 0.3\nbatch_size = 1").replace(
    "[0.002, 0.05]", "[0.002, 0.003, 0.004, 0.005, 0.006, 0.007, 0.008, 0.009]")


def write(folder: Path, text: str = SPEC, name: str = "s.toml") -> Path:
    p = folder / name
    p.write_text(text)
    return p


def snapshot(folder: Path) -> dict:
    """Every entry under ``folder`` with its kind and bytes (what "untouched" means)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = p.read_bytes() if p.is_file() and not p.is_symlink() else p.is_dir()
    return out


def one_line(text: str) -> bool:
    return len(text.strip().splitlines()) == 1 and "Traceback" not in text


def cli_in_process(capsys, *args) -> tuple[int, str]:
    """``harness sweep ARGS`` in this process (fast); returns (exit code, stderr)."""
    code = cli.main(["sweep", *map(str, args)])
    return code, capsys.readouterr().err


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished two-run sweep; tests copy its OUT and damage the copy."""
    tmp = tmp_path_factory.mktemp("finished")
    spec = sweepspec.load(write(tmp))
    summary = sweep.run_sweep(spec, tmp / "out", workers=1)
    assert summary["executed"] == 2
    return spec, tmp / "out"


def copy_out(finished, tmp_path) -> Path:
    _, out = finished
    dst = tmp_path / "out"
    shutil.copytree(out, dst)
    return dst


# --- 1. schedulers -----------------------------------------------------------------------------------

@contextlib.contextmanager
def silent_server():
    """A TCP server that accepts every connection and never sends a byte."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    held, stop = [], threading.Event()

    def serve():
        srv.settimeout(0.1)
        while not stop.is_set():
            with contextlib.suppress(OSError):
                held.append(srv.accept()[0])

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        t.join()
        for c in held:
            c.close()
        srv.close()


# The CLI with the scheduler timeout shortened (the stated 10 s would only make the test slow).
SHORT_TIMEOUT = ("import sys; from el_harness.sweep import execute as sweep; sweep.SCHEDULER_TIMEOUT = 1.0; "
                 "from el_harness.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize("existing", [False, True], ids=["new-out", "existing-out"])
def test_a_scheduler_that_never_answers_is_one_line_within_the_timeout_and_leaves_no_logs(tmp_path, existing):
    pytest.importorskip("dask.distributed", reason='dask is not installed (pip install ".[cluster]")')
    spec = write(tmp_path)
    out = tmp_path / "deep" / "out"
    if existing:
        out.mkdir(parents=True)
        (out / "notes.txt").write_text("mine")
    before = snapshot(tmp_path)
    with silent_server() as address:
        t0 = time.monotonic()
        p = subprocess.run([sys.executable, "-c", SHORT_TIMEOUT, "sweep", str(spec), "--out", str(out),
                            "--scheduler", address], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)  # before: a hang, ended here
        elapsed = time.monotonic() - t0
    assert p.returncode == 2 and one_line(p.stderr), p.stderr
    assert "did not answer within 1 s" in p.stderr and address in p.stderr
    # start-up (imports, validation) and the 1 s; the bound is the hang it replaces, not a speed
    assert elapsed < 60
    assert snapshot(tmp_path) == before  # no OUT/logs, no lock file; OUT (and deep/) only if there before


@pytest.mark.parametrize("address,words", [
    ("tls://127.0.0.1:9", "needs the client's certificates"),
    ("ucx://127.0.0.1:9", "ucx:// is not supported"),
    ("inproc://x", "inproc:// is not supported"),
    ("tcp://", "no host and port"),
])
def test_unsupported_or_unconfigured_schedulers_are_one_line(tmp_path, capsys, monkeypatch, address, words):
    pytest.importorskip("dask.distributed", reason='dask is not installed (pip install ".[cluster]")')
    for k in list(os.environ):
        if k.startswith("DASK_DISTRIBUTED__COMM__TLS"):
            monkeypatch.delenv(k)
    code, err = cli_in_process(capsys, write(tmp_path), "--out", tmp_path / "o", "--scheduler", address)
    assert code == 2 and one_line(err) and words in err, err
    assert not (tmp_path / "o").exists()


def test_tls_with_certificates_in_dask_configuration_connects(tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason='dask is not installed (pip install ".[cluster]")')
    import dask
    from distributed.security import Security

    if not shutil.which("openssl"):
        pytest.skip("openssl is needed to make a certificate")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(cert),
                    "-days", "1", "-subj", "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True)
    c, k = str(cert), str(key)
    sec = Security(tls_ca_file=c, tls_scheduler_cert=c, tls_scheduler_key=k, tls_client_cert=c, tls_client_key=k,
                   require_encryption=True)
    with distributed.LocalCluster(n_workers=0, processes=False, security=sec, protocol="tls://", host="127.0.0.1",
                                  dashboard_address=None) as cluster, \
            dask.config.set({"distributed.comm.tls.ca-file": c, "distributed.comm.tls.client.cert": c,
                             "distributed.comm.tls.client.key": k}):
        assert cluster.scheduler_address.startswith("tls://")
        ex = sweep.DaskPool(cluster.scheduler_address, timeout=10.0)
        try:
            assert ex.client.scheduler_info()["address"] == cluster.scheduler_address
        finally:
            ex.close()


# --- 2, 3. stop signals --------------------------------------------------------------------------------

def start_sweep(spec_path: Path, out: Path, workers: int = 2) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "el_harness", "sweep", str(spec_path), "--out", str(out), "--workers",
                             str(workers), "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def wait_for_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    path = out / "results.jsonl"
    while time.monotonic() < deadline and proc.poll() is None:
        if path.is_file() and path.read_text().count("\n") >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {n} rows in {path} (sweep exit {proc.poll()})")


def finished_logs_have_rows(out: Path) -> list[str]:
    """Finished runs (a log whose run record says completed) without their row: what must be empty."""
    from el_harness.log import read_summary

    rows = {r["key"]: r for r in map(json.loads, (out / "results.jsonl").read_text().splitlines())}
    lost = []
    for log in (out / "logs").glob("*.mcap"):
        key = log.stem.split("-", 1)[1]
        if read_summary(log)["metadata"]["run"]["status"] == "completed" and rows.get(key, {}).get("status") != "completed":
            lost.append(log.name)
    return lost


@pytest.mark.parametrize("to", ["pid", "group"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_signal_keeps_finished_rows_and_leaves_no_process(tmp_path, sig, to):
    """``timeout`` signals the sweep alone (pid); a batch scheduler or a terminal the whole group.
    Before, SIGTERM killed the workers' pool (orphaned workers, forkserver, resource tracker)
    and the rows of runs finished in flight; a group SIGTERM also killed the forkserver, after
    which the pool took its live workers for dead."""
    out = tmp_path / "out"
    proc = start_sweep(write(tmp_path, LONG), out)
    wait_for_rows(out, 1, proc)
    (os.kill if to == "pid" else os.killpg)(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == signals.EXIT_CODES[sig.name], stderr
    summary = json.loads(stdout)
    assert summary["interrupted"] and summary["status"]["completed"] >= 1
    assert not wait_until_gone(proc.pid), live_in_session(proc.pid)
    assert finished_logs_have_rows(out) == []
    assert not list((out / "logs").glob("*.partial"))  # runs in flight stopped with finished logs
    again = json.loads(run_cli("sweep", str(tmp_path / "s.toml"), "--out", str(out), "--workers", "2",
                               "--json").stdout)
    assert again["skipped"] == summary["status"]["completed"] and again["status"]["completed"] == 8


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("when", ["last-row", "tables"])
def test_a_signal_after_every_run_finished_changes_nothing(tmp_path, monkeypatch, capsys, sig, when):
    """Before: exit 130 and "rerun the same command to finish" though nothing was left to run
    (or, during the table's rewrite, an interrupt with no summary)."""
    # Sent to this process: within cli.main (or signals.raising) a signal is never fatal to pytest.
    if when == "tables":  # during the table's rewrite, after the pool closed
        real = sweeptable.write_tables

        def signalling(*a, **k):
            os.kill(os.getpid(), sig)
            return real(*a, **k)

        monkeypatch.setattr(sweeptable, "write_tables", signalling)
        code = cli.main(["sweep", str(write(tmp_path)), "--out", str(tmp_path / "out"), "--workers", "1"])
        printed = capsys.readouterr()
        assert code == 0, printed.err
        assert "sweep s: 2 runs" in printed.out and "rerun" not in printed.out
    else:  # as the last run's row comes in
        def progress(done, total):
            if done == total:
                os.kill(os.getpid(), sig)

        with signals.raising():
            summary = sweep.run_sweep(sweepspec.load(write(tmp_path)), tmp_path / "out", workers=1, progress=progress)
        assert not summary["interrupted"] and summary["status"]["completed"] == 2
    assert len(sweeptable.read_rows(tmp_path / "out" / "results.jsonl")) == 2


# A stop signal while the interpreter tears down after the command (simulated by an exit hook
# that runs after the sweep's own, as a signal that comes then would).
LATE_SIGNAL = """
import atexit, os, signal, sys, time
from el_harness.cli import main
atexit.register(lambda: (os.kill(os.getpid(), signal.{sig}), time.sleep(0.2)))
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_interpreter_exits_keeps_the_exit_code(tmp_path, sig):
    """Before: the summary printed, then death by the signal (-2 / -15), as if interrupted."""
    p = subprocess.run([sys.executable, "-c", LATE_SIGNAL.format(sig=sig), "sweep", str(write(tmp_path)), "--out",
                        str(tmp_path / "out"), "--workers", "1"], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0 and "sweep s: 2 runs" in p.stdout, (p.returncode, p.stderr)


# --- 4. one sweep per OUT -----------------------------------------------------------------------------

def test_a_second_sweep_into_a_running_ones_out_refuses_naming_it(finished, tmp_path):
    out = copy_out(finished, tmp_path)
    before = snapshot(out)
    with sweeptable.OutLock(out):
        info = json.loads((out / sweeptable.LOCK).read_text())
        p = run_cli("sweep", str(write(tmp_path)), "--out", str(out), "--workers", "1")
    assert p.returncode == 2 and one_line(p.stderr), p.stderr
    assert f"pid {os.getpid()} on {socket.gethostname()}, started {info['started']}" in p.stderr
    assert "in use by another sweep" in p.stderr
    assert snapshot(out) == before  # and the holder removed its lock file on release


def test_a_crashed_sweeps_lock_does_not_block_the_next(finished, tmp_path):
    out = copy_out(finished, tmp_path)
    code = f"import os; from el_harness.sweep import table as sweeptable; sweeptable.OutLock({str(out)!r}).acquire(); os._exit(9)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT, timeout=60).returncode == 9
    assert (out / sweeptable.LOCK).is_file()  # left behind, with the dead holder's details
    summary = sweep.run_sweep(finished[0], out, workers=1)
    assert summary["skipped"] == 2 and not (out / sweeptable.LOCK).exists()


def test_the_lock_survives_its_file_being_removed_by_a_releasing_holder(tmp_path, monkeypatch):
    """The holder removes the file on release: a sweep that opened it just before must not end
    up holding a lock on a name that is gone while a third sweep locks the new file."""
    a = sweeptable.OutLock(tmp_path)
    a.acquire()
    stale = os.open(a.path, os.O_RDWR)  # b's open, just before a releases
    a.release()
    c = sweeptable.OutLock(tmp_path)
    c.acquire()  # the new file
    real_open, calls = os.open, []

    def opening(path, *args):
        calls.append(path)
        return stale if len(calls) == 1 else real_open(path, *args)

    monkeypatch.setattr(sweeptable.os, "open", opening)
    b = sweeptable.OutLock(tmp_path)
    with pytest.raises(InputError, match="in use by another sweep"):
        b.acquire()  # its flock on the old file succeeds; the name points elsewhere; c's file is held
    assert len(calls) == 2
    monkeypatch.undo()
    c.release()


# --- 5. damaged table files ------------------------------------------------------------------------------

def _lines(out):
    return (out / "results.jsonl").read_bytes().splitlines(keepends=True)


def _set_line(out, k, data: bytes):
    lines = _lines(out)
    lines[k] = data
    (out / "results.jsonl").write_bytes(b"".join(lines))


DAMAGE = {
    "jsonl-not-utf8": (lambda o: _set_line(o, 0, _lines(o)[0][:20] + b"\xff\xfe" + _lines(o)[0][20:]),
                       r"results\.jsonl, line 1: not UTF-8"),
    "jsonl-no-index": (lambda o: _set_line(o, 1, (json.dumps({k: v for k, v in json.loads(_lines(o)[1]).items()
                                                              if k != "index"}) + "\n").encode()),
                       r"results\.jsonl, line 2: a row without index"),
    "jsonl-int-key": (lambda o: _set_line(o, 0, (json.dumps({**json.loads(_lines(o)[0]), "key": 7}) + "\n").encode()),
                      r"results\.jsonl, line 1: key must be a non-empty string"),
    "jsonl-not-object": (lambda o: _set_line(o, 0, b"[1, 2]\n"), r"results\.jsonl, line 1: not a JSON object"),
    "jsonl-garbage": (lambda o: _set_line(o, 0, b"}{ nonsense\n"), r"results\.jsonl, line 1: not a JSON row"),
    "jsonl-bad-status": (lambda o: _set_line(o, 1, (json.dumps({**json.loads(_lines(o)[1]), "status": "fine"})
                                                    + "\n").encode()), r"line 2: status must be one of"),
    "jsonl-directory": (lambda o: ((o / "results.jsonl").unlink(), (o / "results.jsonl").mkdir()),
                        r"results\.jsonl is a directory, not a file"),
    "csv-directory": (lambda o: ((o / "results.csv").unlink(), (o / "results.csv").mkdir()),
                      r"results\.csv is a directory, not a file"),
    "csv-not-utf8": (lambda o: (o / "results.csv").write_bytes((o / "results.csv").read_bytes() + b"\x80\n"),
                     r"results\.csv, line 4: not UTF-8"),
    "csv-no-index": (lambda o: (o / "results.csv").write_text("a,b\n1,2\n"), r"results\.csv, line 1: not a sweep table"),
    "manifest-garbage": (lambda o: (o / "sweep.json").write_bytes(b"\x00\x01"), r"sweep\.json is not a sweep manifest"),
    "manifest-directory": (lambda o: ((o / "sweep.json").unlink(), (o / "sweep.json").mkdir()),
                           r"sweep\.json is a directory"),
    "superseded-not-utf8": (lambda o: (o / "superseded.jsonl").write_bytes(b'{"index": 0, "key": "\xff"}\n'),
                            r"superseded\.jsonl, line 1: not UTF-8"),
    "logs-a-file": (lambda o: (shutil.rmtree(o / "logs"), (o / "logs").write_text("x")), r"logs exists and is not a folder"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_damaged_table_files_are_one_line_and_left_untouched(finished, tmp_path, case):
    out = copy_out(finished, tmp_path)
    damage, message = DAMAGE[case]
    damage(out)
    before = snapshot(out)
    with pytest.raises(InputError, match=message) as exc:  # before: UnicodeDecodeError, KeyError, IsADirectoryError...
        sweep.run_sweep(finished[0], out, workers=1)
    assert "\n" not in str(exc.value)
    assert snapshot(out) == before


def test_a_damaged_table_through_the_cli_is_exit_2_and_one_line(finished, tmp_path, capsys):
    out = copy_out(finished, tmp_path)
    _set_line(out, 0, b'{"index": 0, "key": "\xff"}\n')
    code, err = cli_in_process(capsys, write(tmp_path), "--out", out, "--workers", "1")
    assert code == 2 and one_line(err) and "results.jsonl, line 1" in err, err


def test_a_row_torn_by_a_kill_anywhere_in_the_file_is_run_again(finished, tmp_path):
    """A kill mid-write leaves a row cut short; the next sweep's appender ends its line, so after
    a second kill it sits in the middle of the file: still a cut, not damage."""
    out = copy_out(finished, tmp_path)
    lines = _lines(out)
    (out / "results.jsonl").write_bytes(lines[0] + lines[1][:37] + b"\n" + b'{"index": 7, "ke\n')
    summary = sweep.run_sweep(finished[0], out, workers=1)
    assert (summary["skipped"], summary["executed"]) == (1, 1)
    assert [r["index"] for r in map(json.loads, _lines(out))] == [0, 1]


@pytest.mark.parametrize("text,torn", [
    ('{"index": 5, "ke', True), ('{"index": 5, "key": "a\\u00', True), ('{"a": [1, 2', True), ('{"a": -1.5e', True),
    ('{"a": 1} x', False), ('{"a": 1 2', False), ('{"a" 1', False), ('[1, 2', False), ('nonsense', False),
    ('{"a": 1, 2', False),
])
def test_what_counts_as_a_row_cut_short(text, torn):
    assert sweeptable.is_torn(text) is torn


def test_every_prefix_of_a_written_row_counts_as_cut_short():
    row = {"index": 3, "key": "k", "x": 1.5e-05, "message": 'a "b" \\ é\n', "t_end": None, "v": [1, {"z": True}],
           "inf": float("inf"), "final": False}
    line = json.dumps(row)
    assert [k for k in range(1, len(line)) if not sweeptable.is_torn(line[:k])] == []


# --- 6, 7. workers and --out ---------------------------------------------------------------------------------

def test_an_absurd_worker_count_is_one_line(tmp_path, capsys):
    code, err = cli_in_process(capsys, write(tmp_path), "--out", tmp_path / "o", "--workers", "3000000000")
    assert code == 2 and one_line(err) and "--workers must be at most" in err and "per CPU" in err, err
    spec = write(tmp_path, SPEC.replace("plots = false", "plots = false\nworkers = 3000000000"), "w.toml")
    code, err = cli_in_process(capsys, spec, "--out", tmp_path / "o")
    assert code == 2 and one_line(err) and "the sweep file's workers (w) must be at most" in err, err
    assert not (tmp_path / "o").exists()
    assert sweepspec.check_workers(sweepspec.max_workers(), "x") == sweepspec.max_workers()


@pytest.mark.parametrize("kind", ["regular-file", "under-proc", "long-name", "under-a-file"])
def test_an_unusable_out_is_one_line(tmp_path, capsys, kind):
    (tmp_path / "f").write_text("keep")
    out = {"regular-file": tmp_path / "f", "under-proc": Path("/proc/self/sweep-out"),
           "long-name": tmp_path / ("x" * 300), "under-a-file": tmp_path / "f" / "out"}[kind]
    code, err = cli_in_process(capsys, write(tmp_path), "--out", out, "--workers", "1")
    assert code == 2 and one_line(err) and "--out" in err, err
    assert (tmp_path / "f").read_text() == "keep"

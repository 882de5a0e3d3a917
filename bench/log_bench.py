"""Benchmark: writing and reading run logs (el_harness.log) against their targets.

Targets (log issue): loading a 20 s, 1 kHz log with the runner's five channels back into
arrays takes at most 1 s; writing it runs at >= 100k messages/s end to end (open, every
block, metadata, close with fsync and rename). The five channels: /state {q:2, qvel:2},
/reference {qd:2, qd_dot:2, qd_ddot:2}, /tracking {e:2, edot:2, rho:1, margin:2},
/control {u:2, tau:2, disturbance:2}, /internals {S:2, xi:2, theta_hat:1} (100k messages).

Also timed in the same process, for scale: the naive path (``json.dumps`` and
``Writer.add_message`` per message; ``mcap.reader`` with ``json.loads`` per message), and
``read_summary`` on this log and on one with as many chunks as a ~1 GB log (about 5000 at
the default 0.5 s flush interval; read_summary reads no chunk, so only their count matters).
Every repeat is printed; the machine is a noisy shared 2-core VM, so read the spread, not
one number.

    .venv/bin/python bench/log_bench.py [--seconds 20] [--rate 1000] [--block 100] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import tempfile
import time

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from el_harness.log import RunLogWriter, read_log, read_summary

CHANNELS = {
    "/state": {"q": 2, "qvel": 2},
    "/reference": {"qd": 2, "qd_dot": 2, "qd_ddot": 2},
    "/tracking": {"e": 2, "edot": 2, "rho": 1, "margin": 2},
    "/control": {"u": 2, "tau": 2, "disturbance": 2},
    "/internals": {"S": 2, "xi": 2, "theta_hat": 1},
}


def run_data(n: int, dt: float) -> tuple[np.ndarray, dict]:
    """Smooth signals of the shape a run produces (full-precision floats, as from a simulation)."""
    t = np.arange(n) * dt
    data = {}
    for i, (topic, fields) in enumerate(CHANNELS.items()):
        data[topic] = {k: np.sin(np.outer(t, np.arange(1, w + 1)) * (j + 1) + i) * 10.0 ** (j - 2)
                       for j, (k, w) in enumerate(fields.items())}
    return t, data


def write_log(path: pathlib.Path, t, data, block: int, flush_interval: float = 0.5, extra=None) -> float:
    start = time.perf_counter()
    with RunLogWriter(path, flush_interval=flush_interval) as w:
        for topic, fields in CHANNELS.items():
            w.add_channel(topic, fields)
        w.metadata("run", {"model": "two_link_arm", "dt": float(t[1] - t[0]), "bench": True})
        for a in range(0, t.size, block):
            for topic in CHANNELS:
                w.write(topic, t[a:a + block], **{k: v[a:a + block] for k, v in data[topic].items()})
        if extra:
            extra(w)
    return time.perf_counter() - start


def naive_write(path: pathlib.Path, t, data) -> float:
    start = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ids = {topic: w.register_channel(topic, "json", w.register_schema(topic, "jsonschema", b"{}"))
               for topic in CHANNELS}
        for i in range(t.size):
            lt = int(round(t[i] * 1e9))
            for topic, fields in data.items():
                msg = {"t": float(t[i]), **{k: v[i].tolist() for k, v in fields.items()}}
                w.add_message(ids[topic], lt, json.dumps(msg).encode(), lt)
        w.finish()
    return time.perf_counter() - start


def naive_read(path: pathlib.Path) -> float:
    start = time.perf_counter()
    rows: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            rows.setdefault(channel.topic, []).append(json.loads(message.data))
    for topic, msgs in rows.items():
        for k in CHANNELS[topic]:
            np.array([m[k] for m in msgs])
    return time.perf_counter() - start


def timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def show(name: str, seconds: list[float], messages: int | None = None, target: str = "") -> None:
    scale, unit = (1e3, "ms") if max(seconds) < 0.1 else (1.0, "s")
    runs = " ".join(f"{s * scale:.3g}" for s in seconds)
    line = (f"{name:<46} best {min(seconds) * scale:6.3g} {unit:<2}  median "
            f"{statistics.median(seconds) * scale:6.3g} {unit:<2}  [runs, {unit}: {runs}]")
    if messages:
        best, median = messages / min(seconds) / 1e3, messages / statistics.median(seconds) / 1e3
        line += f"  -> {best:6.0f}k msg/s best, {median:.0f}k median"
    print(line + (f"   {target}" if target else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--block", type=int, default=100, help="samples per write() call")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--many-chunks", type=int, default=5000, help="chunks in the read_summary log")
    ap.add_argument("--pad-mb", type=int, default=0,
                    help="also attach this many MB to that log (1024: a literal 1 GB file; needs ~3 GB RAM)")
    args = ap.parse_args()
    n = int(round(args.seconds * args.rate))
    t, data = run_data(n, 1.0 / args.rate)
    messages = n * len(CHANNELS)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        path = tmp / "run.mcap"
        print(f"log: {args.seconds:g} s at {args.rate:g} Hz, {len(CHANNELS)} channels = {messages} messages, "
              f"blocks of {args.block} samples (noisy 2-core machine: compare runs, not digits)")
        writes = [write_log(path, t, data, args.block) for _ in range(args.repeat)]
        size = path.stat().st_size
        reads = [timed(read_log, path) for _ in range(args.repeat)]
        got = read_log(path)
        assert all(np.array_equal(got.channels[tp][k], v) for tp in CHANNELS for k, v in data[tp].items())
        summaries = [timed(read_summary, path) for _ in range(args.repeat)]
        naive_path = tmp / "naive.mcap"
        naive_writes = [naive_write(naive_path, t, data) for _ in range(max(1, args.repeat - 1))]
        naive_reads = [naive_read(naive_path) for _ in range(max(1, args.repeat - 1))]
        many = tmp / "many.mcap"
        m = max(args.many_chunks, 1)
        t_many, data_many = run_data(2 * m, 1e-3)  # two samples per 2 ms flush window: one chunk each
        pad = (lambda w: w.attachment("pad.bin", "application/octet-stream", bytes(args.pad_mb << 20))
               if args.pad_mb else None)
        write_log(many, t_many, data_many, block=2, flush_interval=2e-3, extra=pad)
        many_size = many.stat().st_size
        chunks = read_summary(many)["chunk_count"]
        many_summaries = [timed(read_summary, many) for _ in range(args.repeat)]

    print(f"file: {size / 1e6:.2f} MB ({size / messages:.0f} B/message, zstd)")
    show("write (RunLogWriter, open..close)", writes, messages, "target >= 100k msg/s")
    show("read_log (all arrays, every check)", reads, messages, "target: load <= 1 s")
    show("read_summary", summaries)
    show(f"read_summary, {chunks} chunks, {many_size / 1e6:.0f} MB", many_summaries, None,
         "target: well under 1 s on a 1 GB log (~5000 chunks)")
    show("naive write (json.dumps + add_message)", naive_writes, messages)
    show("naive read (mcap.reader + json.loads)", naive_reads, messages)
    ok_write = messages / statistics.median(writes) >= 100e3
    ok_read = statistics.median(reads) <= 1.0
    print(f"targets (median): write {'met' if ok_write else 'MISSED'}, load {'met' if ok_read else 'MISSED'}")


if __name__ == "__main__":
    main()

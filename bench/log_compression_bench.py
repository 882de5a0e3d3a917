"""Benchmark: the zstd level of a run log's chunks, ``format.ZSTD_LEVEL`` against level 3
(what mcap 1.6.0 writes when left alone: zstandard's default).

Takes the chunks of real logs, decompressed: by default those of four logged 2 s runs made
here (``arm-nfctsm`` on ``engine`` and ``analytic``, ``car-nfctsm`` and
``arm-funnel-blr2018`` on ``engine``; the analytic run at ``--quick``'s tolerances), or with
``--logs DIR`` every ``*.mcap`` under DIR (e.g. a ``harness reproduce`` folder). Compresses
them all at each level, alternately, best of ``--repeat`` CPU seconds (``time.process_time``),
and prints per level the compress and decompress time and the compressed size, and the ratios
(``ZSTD_LEVEL`` / level 3).

    .venv/bin/python bench/log_compression_bench.py [--logs DIR] [--repeat 5]

The machine is a noisy shared 2-core VM: compare the levels of one invocation, not digits.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import zstandard
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from el_harness.log.format import ZSTD_LEVEL

LIBRARY_DEFAULT = 3
RUNS = (("arm-nfctsm", "engine"), ("arm-nfctsm", "analytic"), ("car-nfctsm", "engine"),
        ("arm-funnel-blr2018", "engine"))


def chunk_contents(paths: list[Path]) -> list[bytes]:
    """The uncompressed content of every chunk of ``paths``."""
    out = []
    for p in paths:
        with open(p, "rb") as f:
            for rec in StreamReader(f, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    if rec.compression != "zstd":
                        raise SystemExit(f"{p}: a {rec.compression or 'uncompressed'} chunk; this bench compares zstd levels")
                    out.append(zstandard.decompress(rec.data, max_output_size=rec.uncompressed_size))
    return out


def made_logs(folder: Path) -> list[Path]:
    from el_harness.sim import runner, scenario

    paths = []
    for name, backend in RUNS:
        over = ["simulation.rtol=1e-5", "simulation.atol=1e-7"] if backend == "analytic" else []
        sc = scenario.load(name, over, 2.0)
        paths.append(Path(runner.run(sc, backend, log_file=folder / f"{name}-{backend}.mcap").log))
    return paths


def cpu(fn) -> tuple[float, object]:
    start = time.process_time()
    out = fn()
    return time.process_time() - start, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=Path, help="take the chunks of every *.mcap under this folder")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        paths = sorted(args.logs.rglob("*.mcap")) if args.logs else made_logs(Path(tmp))
        if not paths:
            raise SystemExit(f"no *.mcap under {args.logs}")
        chunks = chunk_contents(paths)
    raw = sum(map(len, chunks))
    print(f"{len(paths)} logs, {len(chunks)} chunks, {raw / 1e6:.1f} MB of JSON messages and records")
    levels = (LIBRARY_DEFAULT, ZSTD_LEVEL)
    best = {lvl: [float("inf"), float("inf"), 0] for lvl in levels}
    for _ in range(args.repeat):
        for lvl in levels:
            t_c, packed = cpu(lambda: [zstandard.compress(c, level=lvl) for c in chunks])
            t_d, back = cpu(lambda: [zstandard.decompress(c) for c in packed])
            assert back == chunks
            b = best[lvl]
            b[0], b[1], b[2] = min(b[0], t_c), min(b[1], t_d), sum(map(len, packed))
    for lvl in levels:
        c, d, size = best[lvl]
        name = "mcap's default" if lvl == LIBRARY_DEFAULT else "ZSTD_LEVEL"
        print(f"level {lvl} ({name}): compress {c:.3f} s CPU, decompress {d:.3f} s CPU, {size / 1e6:.1f} MB")
    (c3, d3, s3), (c1, d1, s1) = best[LIBRARY_DEFAULT], best[ZSTD_LEVEL]
    print(f"ratio level {ZSTD_LEVEL} / level {LIBRARY_DEFAULT}: compress {c1 / c3:.2f}, decompress {d1 / d3:.2f}, "
          f"size {s1 / s3:.3f}")


if __name__ == "__main__":
    main()

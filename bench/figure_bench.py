"""Benchmark: what the paper figures of a reproduction cost, decoding their logs against drawing.

Reads a finished ``harness reproduce`` output folder (its ``report.json`` and logs), times
decoding the logs the paper figures draw (what each figure job did before runs passed their
rows back, ``report.figure_channels``) and drawing the 14 figures from the decoded channels,
and prints both (CPU seconds of this process) and their ratio.

    .venv/bin/python bench/figure_bench.py --report logs/reproduce   # after harness reproduce [--quick]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from el_harness.log import read_log
from el_harness.reproduce import report


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", type=Path, required=True, help="a harness reproduce --out folder")
    args = ap.parse_args()
    data = json.loads((args.report / "report.json").read_text())
    groups = report.figure_groups(2)
    figure = [report.figure_data(data["runs"], data["config"]["tf"], g) for g in groups]
    runs = {r["log"]: r for f in figure for r in f["runs"] if r["log"]}
    c0 = time.process_time()
    for path, r in runs.items():
        r["channels"] = report.figure_channels(read_log(path, channels=list(report.FIGURE_FIELDS)).channels)
    decode = time.process_time() - c0
    with tempfile.TemporaryDirectory() as tmp:
        report.draw_figure(figure[0], Path(tmp), groups[0][0])  # fonts and caches, untimed
        c0 = time.process_time()
        for f, g in zip(figure, groups):
            for k in g:
                report.draw_figure(f, Path(tmp), k)
        draw = time.process_time() - c0
    print(f"{len(runs)} logs the figures draw: decoding {decode:.2f} s CPU; drawing the "
          f"{sum(map(len, groups))} figures from the channels {draw:.2f} s CPU; decoding / drawing {decode / draw:.2f}")


if __name__ == "__main__":
    main()

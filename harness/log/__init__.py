"""Run logs as MCAP files: the one import for writing, reading and salvaging them.

    from el_harness.log import RunLogWriter, read_log, read_summary, recover

    with RunLogWriter(pathlib.Path("logs/run.mcap"), flush_interval=0.5) as log:
        log.add_channel("/state", {"q": 2, "qvel": 2})
        log.metadata("run", {"model": "two_link_arm", "dt": 1e-3})
        log.write("/state", t, q=q, qvel=qvel)          # t (n,), q (n, 2), qvel (n, 2)
        log.event(t[-1], "INFO", "runner", "done")
    data = read_log("logs/run.mcap")                    # data.channels["/state"]["q"]: (n, 2)

Modules: :mod:`el_harness.log.format` (the format: JSON messages with Foxglove-plottable
schemas, exact float encoding, CRC coverage), :mod:`el_harness.log.writer` (writing, crash
safety), :mod:`el_harness.log.reader` (checked reading, the summary, salvage). Every failure is a
:class:`~el_harness.errors.LogError`. ``el_harness.foxglove`` (``harness replay LOG
--foxglove-layout FILE``) writes a Foxglove layout made for any one of these logs.
"""

from el_harness.log.reader import LogData, Salvage, read_log, read_summary, recover
from el_harness.log.writer import RunLogWriter

__all__ = ["LogData", "RunLogWriter", "Salvage", "read_log", "read_summary", "recover"]

"""What the log tests share: a deterministic run log (writer, samples as a function of t) and
its checks."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from el_harness.log import RunLogWriter, read_log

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

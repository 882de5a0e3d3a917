"""What is left of a process session: the sweep fault tests and the sweep-signals campaign."""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path


def live_in_session(sid: int) -> list[str]:
    """Processes of session ``sid`` that still run (zombies are dead: only not yet reaped)."""
    left = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        with contextlib.suppress(OSError):
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[3]) == sid and fields[0] != "Z":
                left.append(f"{pid} {Path(f'/proc/{pid}/cmdline').read_text().replace(chr(0), ' ')[:120]}")
    return left


def wait_until_gone(sid: int, timeout: float = 15.0) -> list[str]:
    """What is left of a session once its leader exited (``pools.end_helpers`` reaps the
    forkserver and the resource tracker before it exits; a leader killed outright leaves them to
    end a moment after it, when their pipes from it close)."""
    deadline = time.monotonic() + timeout
    while (left := live_in_session(sid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left

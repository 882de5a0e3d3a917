"""A preload module for tests/test_pools.py: notes, in the file named by $POOL_EXIT_PROBE, which
of its exit hook and its tear-down (a module global's ``__del__``) ran, and in which process."""

import atexit
import os

_PATH = os.environ["POOL_EXIT_PROBE"]


def _note(what: str, open=open, getpid=os.getpid, path=_PATH) -> None:
    # defaults: by tear-down time the module's globals and the builtins may be gone
    with open(path, "a") as f:
        f.write(f"{getpid()} {what}\n")


class _Teardown:
    def __del__(self):
        _note("teardown")


KEEP = _Teardown()
atexit.register(_note, "hook")
_note("imported")

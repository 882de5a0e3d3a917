"""Points numba's on-disk cache at a folder keyed by the hash of this project's sources.

numba invalidates a cached function only when *its own* file changes, not when a function
it calls (a law kernel inside the dispatch, a model kernel inside the engine loop) does: a
stale kernel would run silently. Keying the whole cache on every source file of
``models/``, ``controllers/`` and ``harness/`` makes any edit start a fresh cache.
Imported first by each package, before numba is.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


def _configure() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    h = hashlib.sha256()
    for pkg in ("models", "controllers", "harness"):
        for path in sorted((_ROOT / pkg).glob("*.py")):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "el-harness" / "numba"
    os.environ["NUMBA_CACHE_DIR"] = str(base / h.hexdigest()[:16])


_configure()

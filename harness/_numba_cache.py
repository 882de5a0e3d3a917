"""Points numba's on-disk cache at a folder keyed by the hash of this project's sources.

numba invalidates a cached function only when *its own* file changes, not when a function
it calls (a law kernel inside the dispatch, a model kernel inside the engine loop) does: a
stale kernel would run silently. Keying the whole cache on every source file of
``models/``, ``controllers/`` and ``harness/`` makes any edit start a fresh cache.
Imported first by each package, before numba is.

``sources_sha256`` is that hash, and the one place that says which files are "the harness's
sources": a resumed sweep keys its rows on it too (``el_harness.sweep.spec.run_key``), so a file
that can change a run's result (added here, for the cache's sake or the results') can never
leave a stale kernel or a stale row behind.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
_SOURCES = (("models", ("*.py", "*.xml")), ("controllers", ("*.py",)), ("harness", ("*.py",)))
"""Folder and file patterns of the sources; the models' MJCF is there because the plant (and
its analytic twin's parameters) is read from it, so an edit of it changes results."""


@functools.cache
def sources_sha256() -> str:
    """SHA-256 (hex) of the harness's sources: every file of ``_SOURCES``, names and bytes.

    Computed once per process, when the package is first imported: it describes the code the
    process runs, even if the files are edited while it runs.
    """
    h = hashlib.sha256()
    for pkg, patterns in _SOURCES:
        # recursive: a kernel in a subpackage left out of the key would run stale
        paths = sorted({p for pattern in patterns for p in (_ROOT / pkg).rglob(pattern)
                        if "__pycache__" not in p.parts})
        for path in paths:
            h.update(path.relative_to(_ROOT).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _writable(path: Path) -> str | None:
    """None if ``path`` is (or could be made) a folder numba can write into; else why not."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        return e.strerror or str(e)
    return None


def _configure() -> None:
    sources_sha256()  # now, at the first import: the code this process runs
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen is None:
        base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "el-harness" / "numba"
        chosen = str(base / sources_sha256()[:16])
    why = _writable(Path(chosen))
    if why is not None:
        # numba would fail at the first cached kernel ("no locator available"), a traceback
        # from deep inside the import; a private temporary folder keeps the harness working.
        fallback = Path(tempfile.gettempdir()) / f"el-harness-numba-{os.getuid()}" / sources_sha256()[:16]
        _writable(fallback)  # made now; if even that fails, numba's own error is all that is left
        sys.stderr.write(f"harness: note: numba's cache folder {chosen} is not writable ({why}); compiling into "
                         f"{fallback} instead (set XDG_CACHE_HOME or NUMBA_CACHE_DIR to choose)\n")
        chosen = str(fallback)
    os.environ["NUMBA_CACHE_DIR"] = chosen  # also for worker processes, which inherit it
    if "numba" in sys.modules:
        # numba read its configuration when it was imported, before this: a script that imports
        # numba first would have every kernel decorated from now on cache beside its source
        # (``__pycache__``), keyed on that one file's stamp (stale kernels, and entries of a
        # former layout that no longer import). The compiler rereads the environment only when
        # it compiles, after the decorations chose their cache folders.
        from numba.core import config

        config.CACHE_DIR = chosen


_configure()

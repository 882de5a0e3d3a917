"""el_harness._numba_cache: the cache folder is keyed on the sources, and an unwritable one is replaced."""

import os

from el_harness import _numba_cache


def test_an_unwritable_cache_folder_falls_back_with_one_note(tmp_path, monkeypatch, capsys):
    """numba raised 'cannot cache function ...: no locator available' from inside the import
    (seen as a user whose home and checkout are read-only)."""
    (tmp_path / "afile").write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "afile" / "cache"))  # unwritable even for root
    _numba_cache._configure()
    chosen = os.environ["NUMBA_CACHE_DIR"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("harness: note: numba's cache folder") and chosen in err[0]
    assert chosen.endswith(_numba_cache.sources_sha256()[:16]) and os.path.isdir(chosen)


def test_a_writable_cache_folder_is_kept_without_a_word(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    _numba_cache._configure()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "cache") and not capsys.readouterr().err


def test_numba_imported_first_still_caches_in_the_keyed_folder(tmp_path):
    """A script that imports numba before the harness (bench/engine_bench.py did) had every
    kernel cached beside its source, keyed on that file alone: stale kernels, and entries of a
    former package layout that failed to load."""
    import subprocess
    import sys

    script = ("import numba, os\n"
              "from el_harness.sim import closedloop\n"
              "print(closedloop.controller_eval._cache._cache_path)\n"
              "print(os.environ['NUMBA_CACHE_DIR'])\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)  # the harness chooses: numba, imported first, saw no folder
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    path, chosen = proc.stdout.split()
    assert chosen.startswith(str(tmp_path / "el-harness" / "numba")) and path.startswith(chosen)

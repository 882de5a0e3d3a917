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

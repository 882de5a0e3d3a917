"""el_harness._numba_cache: each file's compiled functions are cached under the hash of its source
closure, the loops' closures hold no plant or law, and an unwritable cache folder is replaced."""

import os
from pathlib import Path

import pytest

from el_harness import _numba_cache


def test_an_unwritable_cache_folder_falls_back_with_one_note(tmp_path, monkeypatch, capsys):
    """numba raised 'cannot cache function ...: no locator available' from inside the import
    (seen as a user whose home and checkout are read-only)."""
    (tmp_path / "afile").write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "afile" / "cache"))  # unwritable even for root
    _numba_cache.configure()
    chosen = os.environ["NUMBA_CACHE_DIR"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("harness: note: numba's cache folder") and chosen in err[0]
    assert chosen.startswith(str(Path(os.environ.get("TMPDIR", "/tmp")))) or "el-harness-numba" in chosen
    assert os.path.isdir(chosen)


def test_a_writable_cache_folder_is_kept_without_a_word(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    _numba_cache.configure()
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
    assert f"src-{_numba_cache.closure_sha256('el_harness.sim.closedloop')[:16]}" in path  # and with our locator



def test_each_kernel_is_cached_under_its_own_files_closure():
    from el_harness.controllers import nfctsm
    from el_harness.models import two_link_arm
    from el_harness.sim import engine_backend

    for fn, module in ((nfctsm.kernel, nfctsm), (two_link_arm.dynamics_kernel, two_link_arm),
                       (engine_backend.run_block, engine_backend)):
        assert f"src-{_numba_cache.closure_sha256(module.__name__)[:16]}" in fn._cache._cache_path


BACKENDS = ("el_harness.sim.engine_backend", "el_harness.sim.ode_backend", "el_harness.sim.batch_backend",
            "el_harness.sim.closedloop", "el_harness.controllers.kernels")


def test_the_loops_closures_hold_no_plant_or_law():
    """A loop reaches a plant's or law's kernels only through its tag: were a law module in a
    loop's closure, editing that law would recompile every pair's loop."""
    from el_harness import controllers, models

    builtins = set(controllers.LAWS.values()) | {f"el_harness.models.{n}" for n in models.NAMES}
    assert {"el_harness.controllers.nfctsm", "el_harness.models.two_link_arm"} <= builtins
    for mod in BACKENDS:
        closure = set(_numba_cache.closure(mod))
        assert {mod, "el_harness.controllers.contract"} <= closure  # the bundles they all take
        assert not closure & builtins, (mod, closure & builtins)
    # while a law's own closure does hold what its kernel inlines (the band's ρ(t))
    assert "el_harness.controllers.performance" in _numba_cache.closure("el_harness.controllers.nfctsm")


def test_a_built_in_tag_carries_its_own_closure_hash():
    from el_harness import _tags
    from el_harness.controllers import computed_torque, nfctsm

    assert _tags.sources_sha256(nfctsm) == _numba_cache.closure_sha256("el_harness.controllers.nfctsm")
    assert _tags.sources_sha256(nfctsm) != _tags.sources_sha256(computed_torque)


@pytest.fixture
def fake_tree(monkeypatch):
    """A made-up source tree in place of the real one; the caches cleared before and after."""
    files = {}
    caches = (_numba_cache.modules, _numba_cache.closure, _numba_cache.closure_sha256)

    def clear():
        for c in caches:
            c.cache_clear()

    clear()
    monkeypatch.setattr(_numba_cache, "snapshot", lambda: files)
    yield files
    monkeypatch.undo()
    clear()


def _hashes(files):
    for c in (_numba_cache.modules, _numba_cache.closure, _numba_cache.closure_sha256):
        c.cache_clear()
    return {m: _numba_cache.closure_sha256(m) for m in _numba_cache.modules()}


def test_a_closure_follows_every_import_form_and_nothing_else(fake_tree):
    fake_tree.update({
        Path("harness/__init__.py"): b"",
        Path("harness/loop.py"): b"from el_harness import helper\nfrom el_harness.sub import (  # why\n"
                                 b"    other,  # why\n    deep,\n)\n"
                                 b"def f():\n    import os, \\\n        el_harness.lazy as l\n",
        Path("harness/sub/other.py"): b"",
        Path("harness/helper.py"): b"X = 1\n",
        Path("harness/sub/__init__.py"): b"",
        Path("harness/sub/deep.py"): b"from ..rel import thing  # relative\n",
        Path("harness/rel.py"): b"thing = 2\n",
        Path("harness/lazy.py"): b"",
        Path("harness/unrelated.py"): b"import el_harness.loop\n",  # imports loop; loop does not import it
        Path("models/__init__.py"): b"",
        Path("models/plant.py"): b'XML = "plant.xml"\n',
        Path("models/plant.xml"): b"<mujoco/>",
        Path("models/other.xml"): b"<mujoco/>",
        Path("controllers/__init__.py"): b"",
    })
    assert set(_numba_cache.closure("el_harness.loop")) == {
        "el_harness.loop", "el_harness", "el_harness.helper", "el_harness.sub", "el_harness.sub.deep",
        "el_harness.rel", "el_harness.lazy", "el_harness.sub.other"}
    before, sources = _hashes(fake_tree), _numba_cache.sources_sha256.__wrapped__()
    for edited, changes in (("harness/helper.py", True), ("harness/rel.py", True), ("harness/lazy.py", True),
                            ("harness/unrelated.py", False), ("models/other.xml", False)):
        fake_tree[Path(edited)] += b"\n# edited\n"
        assert (_hashes(fake_tree)["el_harness.loop"] != before["el_harness.loop"]) is changes, edited
        # a sweep's rows are keyed on every source, whichever loop an edit reaches
        assert _numba_cache.sources_sha256.__wrapped__() != sources, edited
        fake_tree[Path(edited)] = fake_tree[Path(edited)][: -len(b"\n# edited\n")]
    assert _hashes(fake_tree) == before
    fake_tree[Path("models/plant.xml")] = b"<mujoco model='x'/>"  # a model's own MJCF is in its closure
    after = _hashes(fake_tree)
    assert after["el_harness.models.plant"] != before["el_harness.models.plant"]
    assert after["el_harness.loop"] == before["el_harness.loop"]

"""el_harness.safeout: output folders usable before work starts; files that replace nothing they did not write."""

import os

import pytest

from el_harness.errors import InputError
from el_harness.safeout import output_dir, write_new


def test_output_dir_creates_parents(tmp_path):
    assert output_dir(tmp_path / "a" / "b").is_dir()


@pytest.mark.parametrize("case", ["file", "under a file", "name too long", "under /proc", "not writable"])
def test_output_dir_refuses_in_one_line_and_leaves_nothing(tmp_path, case):
    (tmp_path / "afile").write_text("keep")
    path = {"file": tmp_path / "afile", "under a file": tmp_path / "afile" / "x",
            "name too long": tmp_path / "new" / ("x" * 300), "under /proc": "/proc/harness-test/x",
            "not writable": tmp_path / "ro"}[case]
    if case == "not writable":
        if os.geteuid() == 0:
            pytest.skip("root writes into any folder")  # the check exists for other users
        (tmp_path / "ro").mkdir(mode=0o500)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(InputError) as err:
        output_dir(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # "new" was made, then removed
    assert (tmp_path / "afile").read_text() == "keep"


def test_write_new_publishes_only_when_complete(tmp_path):
    out = tmp_path / "out.bin"

    def broken(f):
        f.write(b"half")
        raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError):
        write_new(out, broken)
    assert list(tmp_path.iterdir()) == []
    assert write_new(out, lambda f: f.write(b"whole")) == 5 and out.read_bytes() == b"whole"
    with pytest.raises(InputError, match="exists"):
        write_new(out, lambda f: f.write(b"again"))
    write_new(out, lambda f: f.write(b"again"), force=True)
    assert out.read_bytes() == b"again" and oct(out.stat().st_mode & 0o777) != "0o600"

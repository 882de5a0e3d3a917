"""User-input checks and message pieces (el_harness.inputs), each in one place."""

import math

import numpy as np
import pytest

from el_harness.errors import InputError, InvalidParameter, ModelError
from el_harness.inputs import is_real, number, one_line, real, real_array, short, unknown_key


def test_short_cuts_at_the_width():
    assert short("x" * 10) == repr("x" * 10)
    cut = short(list(range(100)), 20)
    assert len(cut) == 20 and cut.endswith("...")
    assert short([1, "a"], 40, encode=lambda v: __import__("json").dumps(v)) == '[1, "a"]'


def test_one_line_folds_white_space_and_names_foreign_types():
    assert one_line(ValueError("a\n  b")) == "a b"
    assert one_line(ValueError("a\n  b"), typed=True) == "ValueError: a b"
    assert one_line(InputError("bad\nkey"), typed=True) == "bad key"  # the harness's own: already a message


def test_unknown_key_suggests_the_closest():
    err = unknown_key("epsilom", ["epsilon", "k1"], "controller.")
    assert isinstance(err, InputError)
    assert str(err) == "unknown key 'controller.epsilom'; did you mean 'epsilon'? (valid: epsilon, k1)"
    assert "did you mean" not in str(unknown_key("zzz", ["epsilon"], ""))


@pytest.mark.parametrize("v, ok", [(1, True), (1.5, True), (np.float32(2), True), (np.int64(3), True),
                                   (True, False), (np.bool_(True), False), ("1", False), (None, False), ([1], False)])
def test_what_counts_as_a_real_number(v, ok):
    assert is_real(v) is ok


def test_real_and_real_array_raise_the_callers_error():
    assert real(2, "k") == 2.0 and real_array([1, 2], "k").tolist() == [1.0, 2.0]
    assert real_array(3, "k").shape == ()
    with pytest.raises(InvalidParameter, match="k must be a number or a list of numbers"):
        real_array(["a"], "k")
    with pytest.raises(ModelError, match="k must be a number, got"):
        real([1, 2], "k", ModelError)
    with pytest.raises(InvalidParameter, match="too large"):
        real(10**400, "k")


def test_number():
    assert number(3, "t") == 3.0 and isinstance(number(3, "t"), float)
    assert number(None, "t", allow_none=True) is None
    assert number(math.inf, "t", allow_inf=True) == math.inf
    for bad, why in ((True, "must be a number"), (math.nan, "finite"), (math.inf, "finite"), (0.0, "> 0")):
        with pytest.raises(InputError, match=why):
            number(bad, "t", positive=True)

"""Numbers in text output (``el_harness.numfmt``): 4 significant digits, integers whole, no numpy repr."""

import math
import re

import numpy as np
import pytest

from el_harness import numfmt
from el_harness.numfmt import mapping, num, nums

NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:e[-+]?\d+)?(?![\w.])")


def long_numbers(text: str) -> list[str]:
    """The numbers in ``text`` with a fractional part or exponent and more than ``numfmt.DIGITS``
    significant digits (integers are exact and may be long); and every numpy repr."""
    found = re.findall(r"np\.\w+\(", text)
    for m in NUMBER.finditer(text):
        token = m.group(0)
        mantissa = token.lstrip("+-").split("e")[0]
        if "." not in mantissa and "e" not in token:
            continue
        digits = mantissa.replace(".", "").lstrip("0")
        if len(digits) > numfmt.DIGITS:
            found.append(token)
    return found


def test_the_checker_finds_what_it_is_for():
    """Negative control: it flags a 17-digit float and a numpy repr, and passes what num prints."""
    assert long_numbers("q [0.4794249463458944, 1.0]") == ["0.4794249463458944"]
    assert long_numbers("settling time [np.float64(0.3573)]") == ["np.float64("]
    assert long_numbers("steps 200000, seed 12345678, t = 0.3573 s, 1.234e-05, 2e+05") == []


@pytest.mark.parametrize("value,text", [
    (np.float64(0.35734), "0.3573"), (0.1 + 0.2, "0.3"), (1.0, "1"), (123456.0, "1.235e+05"), (1e-5, "1e-05"),
    (np.float32(0.1), "0.1"), (np.int64(200000), "200000"), (7, "7"), (None, "-"), (True, "true"),
    (math.inf, "inf"), (-math.inf, "-inf"), (math.nan, "nan"), ("Euler", "Euler")])
def test_num(value, text):
    assert num(value) == text


def test_units_sequences_and_mappings():
    assert num(0.5, "s") == "0.5 s" and num(None, "s") == "-"
    assert nums([np.float64(0.3573), None, 2]) == "0.3573, -, 2"
    assert nums(np.array([[1.0, 2.5], [3.0, 4.0]])) == "[1, 2.5], [3, 4]"
    assert nums(3.0) == "3" and num([0.25, 0.5]) == "0.25, 0.5" and nums([1e-3, 2e-3], unit="s") == "0.001 s, 0.002 s"
    assert mapping({"q": [0.4794249463458944, 0.8414691089983762], "n": 3}) == "q [0.4794, 0.8415], n 3"


def test_json_default_keeps_every_digit_of_numpy_values():
    import json

    value = {"a": np.float64(0.1) + np.float64(0.2), "b": np.arange(3), "c": np.int64(7), "d": np.bool_(True)}
    assert json.loads(json.dumps(value, default=numfmt.json_default)) == {"a": 0.30000000000000004, "b": [0, 1, 2],
                                                                          "c": 7, "d": True}
    with pytest.raises(TypeError):
        json.dumps({"x": object()}, default=numfmt.json_default)

"""The log format (el_harness.log.format): exact float encoding, what the mcap library reads,
Foxglove's schema rules."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import NonSeekingReader, make_reader

from el_harness.log.format import ChannelFormat, reference_encode
from el_harness.log import read_log
from log_helpers import CHANNELS, signal, write_run


@settings(max_examples=150, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 30), st.just(4)),
                  elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_encoding_round_trips_any_float64(block):
    fmt = ChannelFormat("/x", {"a": 1, "b": 2})
    payloads = fmt.encode(block)
    assert payloads == reference_encode(fmt, block)
    for p in payloads:
        json.loads(p.decode("ascii"), parse_constant=lambda c: pytest.fail(f"non-JSON token {c}"))
    back = fmt.decode(payloads)
    got = np.column_stack([back["t"], back["a"], back["b"]])
    assert np.array_equal(got, block, equal_nan=True)
    assert np.array_equal(np.signbit(got[~np.isnan(got)]), np.signbit(block[~np.isnan(block)]))


SHAPES = {"t only": {}, "one": {"a": 1}, "state": {"q": 2, "qvel": 2},
          "with bounds": {"q": 6, "min_q": 6, "max_q": 6}, "long names": {"theta_hat_of_the_law": 3, "S": 1}}


def special_block(rows: int, columns: int, seed: int) -> np.ndarray:
    """Random values of every scale with NaN (either sign), ±inf, ±0.0 and subnormals strewn in."""
    rng = np.random.default_rng(seed)
    block = rng.standard_normal((rows, columns)) * 10.0 ** rng.integers(-20, 21, (rows, columns))
    specials = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -2.225073858507201e-308,
                         1e16, 1e-5, 0.0001, 1.7976931348623157e308, 1.0, 0.1])
    where = rng.random((rows, columns)) < 0.2
    block[where] = rng.choice(specials, where.sum())
    return block


@pytest.mark.parametrize("rows", [0, 1, 7, 2048, 5000])
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_encode_writes_the_bytes_of_the_template_encoder(shape, rows):
    """The compiled encoder against ``reference_encode`` (Python's repr through ``%``-templates,
    the former encoder), byte for byte; 5000 rows span the reference's 2048-row templates."""
    fmt = ChannelFormat("/x", SHAPES[shape])
    block = special_block(rows, fmt.columns, seed=rows + fmt.columns)
    got = fmt.encode(block)
    assert len(got) == rows
    assert got == reference_encode(fmt, block)
    if rows:
        wide = np.zeros((rows, 2 * fmt.columns), order="F")
        wide[:, ::2] = block
        assert fmt.encode(wide[:, ::2]) == got  # a view in neither C nor Fortran order


def test_encode_comparison_catches_a_one_ulp_or_a_text_change():
    """Negative control: one value a unit in the last place off, or one field's name changed,
    is a mismatch of the comparison above."""
    fmt = ChannelFormat("/x", SHAPES["state"])
    block = special_block(50, fmt.columns, seed=1)
    block[17, 3] = 0.3
    want = reference_encode(fmt, block)
    assert fmt.encode(block) == want
    off = block.copy()
    off[17, 3] = np.nextafter(0.3, 1.0)
    assert [i for i, (a, b) in enumerate(zip(fmt.encode(off), want)) if a != b] == [17]
    renamed = ChannelFormat("/x", {"q": 2, "qdot": 2})
    assert all(a != b for a, b in zip(renamed.encode(block), want))


def test_mcap_library_reads_the_same_messages(tmp_path):
    path = tmp_path / "run.mcap"
    t_all = write_run(path, n=500)
    with open(path, "rb") as f:  # the linear reader checks chunk and data-section CRCs
        msgs = [(ch.topic, json.loads(m.data), m.log_time)
                for _, ch, m in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)]
    state = [(d, lt) for topic, d, lt in msgs if topic == "/state"]
    assert [d["t"] for d, _ in state] == t_all.tolist()
    assert [lt for _, lt in state] == [int(round(x * 1e9)) for x in t_all]
    assert np.array_equal(np.array([d["q"] for d, _ in state]), signal("/state", CHANNELS["/state"], t_all)["q"])
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.message_count == 5 * 500 + 2
        assert [m.name for m in reader.iter_metadata()] == ["run"]
        assert [a.name for a in reader.iter_attachments()] == ["model.xml"]


# --- Foxglove rules ---------------------------------------------------------------------------

def foxglove_fields(schema: dict, path="") -> None:
    """Mirrors Foxglove's JSON-schema parser (mcap-support parseJsonSchema): raises on what it rejects."""
    assert schema["type"] == "object", path
    for name, field in schema["properties"].items():
        if "oneOf" in field:
            assert all(isinstance(alt["const"], (int, float)) for alt in field["oneOf"])
            continue
        assert field["type"] in ("boolean", "string", "number", "integer", "object", "array"), (path, name)
        if field["type"] == "object":
            foxglove_fields(field, f"{path}.{name}")
        if field["type"] == "array":
            assert field["items"]["type"] in ("number", "integer"), (path, name)  # flat numeric: plottable


def no_ref(node) -> bool:
    if isinstance(node, dict):
        return "$ref" not in node and all(no_ref(v) for v in node.values())
    if isinstance(node, list):
        return all(no_ref(v) for v in node)
    return True


def test_schemas_follow_foxglove_rules(tmp_path):
    path = tmp_path / "run.mcap"
    write_run(path, n=50)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id] for c in summary.channels}
    assert set(schemas) == {*CHANNELS, "/events"}
    for topic, s in schemas.items():
        assert s.encoding == "jsonschema"
        schema = json.loads(s.data)
        assert no_ref(schema)
        foxglove_fields(schema)
        if topic == "/events":
            continue
        props = schema["properties"]
        assert props["t"] == {"type": "number", "description": props["t"]["description"]}
        assert {k: (p["type"], p["items"], p["minItems"], p["maxItems"]) for k, p in props.items() if k != "t"} == \
               {k: ("array", {"type": "number"}, w, w) for k, w in CHANNELS[topic].items()}
    log = json.loads(schemas["/events"].data)
    assert schemas["/events"].name == "foxglove.Log"
    props = log["properties"]
    assert props["timestamp"]["properties"].keys() == {"sec", "nsec"}
    assert [a["const"] for a in props["level"]["oneOf"]] == [0, 1, 2, 3, 4, 5]
    assert {k: props[k]["type"] for k in ("message", "name", "file", "line", "t")} == \
           {"message": "string", "name": "string", "file": "string", "line": "integer", "t": "number"}
    ev = read_log(path).events[1]
    assert set(ev) == set(props) == set(log["required"])
    assert isinstance(ev["timestamp"]["sec"], int) and 0 <= ev["timestamp"]["nsec"] < 10**9

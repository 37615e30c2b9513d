"""Fuzzing the file readers: whatever the bytes, only clean ValueErrors (never another error).

The counts here are what docs/reliability.md reports; ``FUZZ_EXAMPLES`` scales them.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import re
import tracemalloc

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta import Allocator, Scenario, generate_scenario
from mrta.files import loads
from mrta.scenario import MAX_COUNT
from mrta.simulate import parse_trace

N = int(os.environ.get("FUZZ_EXAMPLES", "1500"))

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=8), children, max_size=6)
    ),
    max_leaves=30,
)

VALID_SCENARIO = generate_scenario(6, 2, seed=0).to_dict()
VALID_TRACE = Allocator("bigmrta").run(generate_scenario(6, 2, seed=0)).to_trace()

weird = st.one_of(
    json_values,
    st.just([]),
    st.just({}),
    st.just(""),
    st.just(10**400 // 10**200),
    st.just(1e308),
    st.just(-1e308),
    st.just(float("nan")),
    st.just(True),
    st.lists(st.floats(), max_size=4),
    st.just([[[[[[1]]]]]]),
)


def _paths(node, prefix=()):
    """Every path to a value inside a JSON document."""
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node[:3]):
            yield from _paths(value, (*prefix, i))


SCENARIO_PATHS = list(_paths(VALID_SCENARIO))[1:]
TRACE_PATHS = [p for p in _paths(VALID_TRACE) if p][:200]


def _replace(doc, path, value):
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def _only_value_errors(call, *args):
    with contextlib.suppress(ValueError):  # the one allowed failure
        call(*args)


@settings(max_examples=N)
@given(doc=json_values)
def test_random_json_documents_as_scenarios(doc):
    _only_value_errors(Scenario.from_dict, doc)


@settings(max_examples=N)
@given(path=st.sampled_from(SCENARIO_PATHS), value=weird)
def test_mutated_scenarios(path, value):
    _only_value_errors(Scenario.from_dict, _replace(VALID_SCENARIO, path, value))


@settings(max_examples=N)
@given(doc=json_values)
def test_random_json_documents_as_traces(doc):
    _only_value_errors(parse_trace, doc)


@settings(max_examples=N)
@given(path=st.sampled_from(TRACE_PATHS), value=weird)
def test_mutated_traces(path, value):
    _only_value_errors(parse_trace, _replace(VALID_TRACE, path, value))


@settings(max_examples=N)
@given(text=st.text(max_size=200) | st.binary(max_size=200).map(lambda b: b.decode("latin-1")))
def test_random_text_as_json(text):
    _only_value_errors(loads, text)


@settings(max_examples=max(N // 5, 50))
@given(cut=st.integers(0, len(json.dumps(VALID_SCENARIO)) - 1))
def test_truncated_scenario_files(tmp_path_factory, cut):
    path = tmp_path_factory.mktemp("cut") / "s.json"
    path.write_text(json.dumps(VALID_SCENARIO)[:cut])
    _only_value_errors(Scenario.load, path)


def test_deep_nesting_is_a_value_error(tmp_path):
    deep = "[" * 200_000 + "]" * 200_000
    with pytest.raises(ValueError, match=r"^<string>: JSON nested too deeply$"):
        loads(deep)
    path = tmp_path / "deep.json"
    path.write_text(deep)
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: JSON nested too deeply$"):
        Scenario.load(path)
    nested = json.loads("[" * 500 + "]" * 500)  # parses: too deep only for a number
    doc = VALID_SCENARIO | {"tasks": VALID_SCENARIO["tasks"] | {"x": nested}}
    with pytest.raises(ValueError, match=r"^tasks\.x\[0\]: \[\[\[.* must be a number$"):
        Scenario.from_dict(doc)


@pytest.mark.parametrize(
    "path,value,message",
    [
        (("robots", "count"), 10**12, r"robots\.count: 1000000000000 is out of range"),
        (("robots", "count"), 10**7, r"robots\.count: 10000000 is too large \(at most 1000000\)"),
        (("tasks", "x"), [0.5] * (MAX_COUNT + 1), r"tasks\.x: .* is too long \(at most 1000000\)"),
    ],
)
def test_huge_counts_are_refused_without_allocating(path, value, message):
    doc = _replace(VALID_SCENARIO, path, value)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=message):
            Scenario.from_dict(doc)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, f"{peak} bytes allocated before refusing"

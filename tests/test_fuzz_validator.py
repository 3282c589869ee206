"""Fuzz the one scenario validator directly.

Whatever JSON-like garbage goes into ``Scenario.from_dict`` / ``Scenario.from_json`` (nested
dicts and lists, strings, NaN, infinities, huge numbers, bools, None, bytes that are not UTF-8,
deep nesting), the only exception ever raised is ``wispsim.ScenarioError``, and it names a field.
Anything accepted is a clean scenario: it serialises to strict JSON and reads back equal.
"""

from __future__ import annotations

import json
import math
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import wispsim
from wispsim.scenario import FIELDS, Scenario, ScenarioError

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

SECTIONS = [s for s in FIELDS if s]
TOP_FIELDS = list(FIELDS[""])
ALL_DOTTED = TOP_FIELDS + [f"{s}.{f}" for s in SECTIONS for f in FIELDS[s]]
KNOWN_KEYS = TOP_FIELDS + SECTIONS + sorted({f for s in SECTIONS for f in FIELDS[s]})

# ---- strategies --------------------------------------------------------------------------------
# Python ints beyond the float range (from_dict; a 400-digit JSON literal parses to one too)
BEYOND_FLOAT = [2**1024, -(2**1024), 10**400, 10**4000]
huge_ints = st.sampled_from([10**20, -10**20, 2**63, 2**1000, -(2**1000), 10**300] + BEYOND_FLOAT)
numbers = st.one_of(
    st.integers(),
    huge_ints,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -0.0, 1e-320, 5e-324, 1.7976931348623157e308, -1.7976931348623157e308,
                     math.nan, math.inf, -math.inf, 1e308, 2.0, 4, 16, 17, 600, 601]),
)
leaves = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=30),
                   st.sampled_from(["", "nan", "inf", "1e999", "__import__('os')", "linear", "paper", "table"]))
keys = st.one_of(st.sampled_from(KNOWN_KEYS), st.text(max_size=12))
json_like = st.recursive(
    leaves,
    lambda children: st.one_of(st.lists(children, max_size=5), st.dictionaries(keys, children, max_size=5)),
    max_leaves=30,
)


@st.composite
def mutated_defaults(draw):
    """The defaults with a few fields (or whole sections) replaced by garbage: reaches the cross-field rules."""
    raw = Scenario.defaults()
    for _ in range(draw(st.integers(1, 4))):
        dotted = draw(st.sampled_from(ALL_DOTTED + SECTIONS))
        value = draw(json_like)
        if "." in dotted:
            section, name = dotted.split(".")
            if isinstance(raw.get(section), dict):
                raw[section][name] = value
        else:
            raw[dotted] = value
    if draw(st.booleans()):
        raw[draw(keys)] = draw(json_like)
    return raw


@st.composite
def plausible_numbers(draw):
    """Defaults with numeric fields set to in-type values, mostly within each field's own range."""
    raw = Scenario.defaults()
    for _ in range(draw(st.integers(1, 6))):
        section = draw(st.sampled_from(SECTIONS))
        name = draw(st.sampled_from(list(FIELDS[section])))
        spec = FIELDS[section][name]
        if spec.kind in ("float", "opt_float"):
            in_range = st.floats(spec.lo if spec.lo is not None else -1e6, spec.hi if spec.hi is not None else 1e6)
            anywhere = st.floats(allow_nan=False, allow_infinity=False)
            raw[section][name] = draw(st.one_of(in_range, in_range, in_range, anywhere))
        elif spec.kind == "int":
            raw[section][name] = draw(st.integers(-5, 40))
        elif spec.kind == "vector3":
            raw[section][name] = draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3))
        elif spec.kind == "choice":
            raw[section][name] = draw(st.sampled_from(spec.choices))
        elif spec.kind == "float_or_list":
            raw[section][name] = draw(st.one_of(st.floats(-0.5, 1.5), st.lists(st.floats(0, 1), min_size=1, max_size=17)))
    if draw(st.booleans()):
        raw["spin"]["kind"] = "table"
        n = draw(st.integers(0, 5))
        raw["spin"]["table_t_s"] = draw(st.lists(st.one_of(st.floats(-10, 2000), json_like), min_size=n, max_size=n))
        raw["spin"]["table_omega_rad_s"] = draw(st.lists(
            st.one_of(st.lists(st.floats(-1, 1), min_size=3, max_size=3), json_like), min_size=0, max_size=6))
    return raw


# ---- the property ------------------------------------------------------------------------------
_INDEX_RE = re.compile(r"(\[\d+\])+$")


def _check_outcome(call, raw_keys=()):
    try:
        scenario = call()
    except ScenarioError as err:
        assert err.errors, "ScenarioError with no errors"
        for field, message in err.errors:
            assert isinstance(field, str) and field and isinstance(message, str) and message
            assert f"{field}: " in str(err)
            base = _INDEX_RE.sub("", field)
            section, dot, key = base.partition(".")
            named = (field in ("(scenario)", "(file)") or base in ALL_DOTTED or base in SECTIONS
                     or field in raw_keys                                  # an unknown top-level key
                     or (section in SECTIONS and dot and "unknown field" in message))  # unknown key in a section
            assert named, f"error does not name a field: {field!r}: {message}"
        return None
    except Exception as exc:  # noqa: BLE001 - the point of the test
        pytest.fail(f"{type(exc).__name__} escaped the validator: {exc!r}"[:2000])
    assert isinstance(scenario, Scenario)
    text = scenario.to_json()  # strict JSON: raises on NaN/inf if any slipped through
    assert Scenario.from_json(text) == scenario
    return scenario


def _top_keys(raw):
    return {str(k) for k in raw} if isinstance(raw, dict) else set()


@SETTINGS
@given(json_like)
def test_from_dict_garbage_raises_only_scenario_error(raw):
    _check_outcome(lambda: Scenario.from_dict(raw), _top_keys(raw))


@SETTINGS
@given(mutated_defaults())
def test_from_dict_mutated_defaults(raw):
    keys_ = _top_keys(raw) | {f"{s}.{k}" for s in SECTIONS if isinstance(raw.get(s), dict) for k in raw[s]}
    _check_outcome(lambda: Scenario.from_dict(raw), keys_)


@SETTINGS
@given(plausible_numbers())
def test_from_dict_in_type_values_reach_cross_field_rules(raw):
    _check_outcome(lambda: Scenario.from_dict(raw))


@SETTINGS
@given(st.one_of(json_like, mutated_defaults()))
def test_from_json_of_dumped_garbage(raw):
    try:
        text = json.dumps(raw)  # NaN/Infinity tokens included; huge ints as long digit strings
    except ValueError:
        return  # an int too long for Python to print is no JSON text either
    keys_ = _top_keys(raw) | {f"{s}.{k}" for s in SECTIONS if isinstance(raw, dict) and isinstance(raw.get(s), dict) for k in raw[s]}
    _check_outcome(lambda: Scenario.from_json(text), keys_)
    _check_outcome(lambda: Scenario.from_json(text.encode()), keys_)


@SETTINGS
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_from_json_of_random_text_and_bytes(blob):
    _check_outcome(lambda: Scenario.from_json(blob))


@pytest.mark.parametrize("text", [
    "[" * 100_000 + "]" * 100_000,                      # recursion depth
    '{"a":' * 50_000 + "1" + "}" * 50_000,
    "1" * 5000,                                           # int longer than Python's str->int limit
    '{"chain": {"modes": ' + "9" * 5000 + "}}",
    '{"deployment": {"final_length_m": 1e999}}',           # overflows to inf
    '{"deployment": {"final_length_m": NaN}}',
    '{"deployment": {"final_length_m": -Infinity}}',
    '{"name": "\\ud800"}',                                # lone surrogate
    '{"name": "x"} trailing',
    "\ufeff{}",                                           # BOM
    " " * 10 + "{}",
    "null", "true", "[]", '"a string"', "",
    '{"__proto__": {}}', '{"model": {"$ne": 1}}',
    '{"spin": {"kind": "table", "table_t_s": [0, 1], "table_omega_rad_s": [[0, 0, 0], [1e999, 0, 0]]}}',
    '{"spin": {"kind": "table", "table_t_s": [1, 0], "table_omega_rad_s": [[0, 0, 0], [0, 0, 0]]}}',
    '{"spin": {"kind": "table", "table_t_s": [0, NaN], "table_omega_rad_s": [[0, 0, 0], [0, 0, 0]]}}',
])
def test_from_json_edge_cases(text):
    _check_outcome(lambda: Scenario.from_json(text), {"__proto__", "a"})


def test_oversized_upload_is_refused_by_size():
    big = '{"description": "' + "x" * 3_000_000 + '"}'
    with pytest.raises(ScenarioError) as err:
        Scenario.from_json(big)
    assert err.value.field == "(file)"
    with pytest.raises(ScenarioError) as err:
        Scenario.from_json(big.encode())
    assert err.value.field == "(file)"


@pytest.mark.parametrize("value", BEYOND_FLOAT, ids=["2^1024", "-2^1024", "1e400", "1e4000"])
@pytest.mark.parametrize("dotted", ["deployment.final_length_m", "chain.modes", "spin.omega_rad_s",
                                    "chain.damping_ratio", "deployment.duration_s"])
def test_huge_python_ints_name_the_field(dotted, value):
    """Python ints beyond float range are range errors that name the field."""
    section, name = dotted.split(".")
    raw = {section: {name: [value, 0, 0] if FIELDS[section][name].kind == "vector3" else value}}
    with pytest.raises(ScenarioError) as err:
        Scenario.from_dict(raw)
    assert err.value.field.startswith(dotted)


def test_huge_int_literal_in_a_json_upload():
    with pytest.raises(ScenarioError) as err:
        Scenario.from_json('{"deployment": {"final_length_m": 1' + "0" * 400 + "}}")
    assert err.value.field == "deployment.final_length_m"


def test_empty_top_level_key_is_an_unknown_field():
    with pytest.raises(ScenarioError) as err:
        Scenario.from_dict({"": {"anything": 1}})
    assert err.value.field in ("", "(scenario)")


def test_scenario_error_is_exported_and_a_value_error():
    assert wispsim.ScenarioError is ScenarioError and issubclass(ScenarioError, ValueError)

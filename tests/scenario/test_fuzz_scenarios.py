"""Fuzzed scenario files: every document either loads (read and validated,
drake_pbds.scenario.reading.read) or is refused with one line
``<file>: <key path>: <what is wrong>`` (a ConfigError, exit status 2 from
the command line); never another exception, never a hang.

Documents are the project's own scenes (diagrams/*.yaml) mutated by
hypothesis: values replaced by other types, NaN, infinities, huge and tiny
numbers, keys added, removed or misspelled, unknown tags, deep nesting, and
documents that are not a mapping at all. The default size fits the suite's
budget; ``make fuzz`` runs 10,000 (FUZZ_EXAMPLES overrides it)."""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis", reason="pip install 'drake_pbds[test]'")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from drake_pbds.commands.cli import main  # noqa: E402
from drake_pbds.scenario.errors import ConfigError  # noqa: E402
from drake_pbds.scenario.reading import read  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "40"))
TIMEOUT_S = 20  # one document: a hang, not a slow check


def _bases():
    from pydrake.common.yaml import yaml_load

    return [yaml_load(filename=str(p)) for p in sorted((ROOT / "diagrams").glob("*.yaml"))]


BASES = _bases()

# -- documents -------------------------------------------------------------------
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e-308, 5e-324, -1.0, 1e-12, 1e12, 2**63, -2**63]),
    st.integers(min_value=-2**70, max_value=2**70))
WORDS = st.one_of(st.sampled_from(["", "yes", "no", "null", "~", "true", "1e5", "nan", ".inf",
                                   "q", "ee", "!Sphere", "package://nowhere/x.sdf", "\u00e9",
                                   "a" * 300]),
                  st.text(max_size=12))
TAGS = st.sampled_from(["!Nope", "!Sphere", "!Euclidean", "!Linear", "!Circle", "!Static",
                        "!BodyPoint", "!PointAttractor", "!BallDistance", "!Rpy",
                        "!EuclideanAttractor", "!WholeBodyObstacles", "!JointPosture",
                        "!SphereAttractor", "!Identity", "!!str", "!!float", "!<tag:x>"])
KEYS = st.one_of(st.sampled_from(["duration", "time_step", "tree", "nodes", "tasks", "qp",
                                  "robot", "initial", "q", "start", "goal", "obstacles",
                                  "sphere", "center", "radius", "balls", "path", "clearance",
                                  "osqp", "name", "node", "map", "manifold", "_tag", "stifness",
                                  "joint_damping", "velocity_scale", "iiwa_driver", "lookahead",
                                  "turnaround"]),
                 st.text(min_size=1, max_size=8))
LEAVES = st.one_of(NUMBERS, WORDS, st.booleans(), st.none())


def _deep(leaf, depth: int, kind: str):
    for _ in range(depth):
        leaf = [leaf] if kind == "list" else {"k": leaf}
    return leaf


def junk():
    """Any value: a scalar, a small list or mapping of them, a tagged
    mapping, or a deep nest (of lists or mappings, 20-200 levels)."""
    small = st.recursive(
        LEAVES,
        lambda inner: st.one_of(
            st.lists(inner, max_size=4),
            st.dictionaries(KEYS, inner, max_size=4),
            st.builds(lambda t, d: {**d, "_tag": t}, TAGS,
                      st.dictionaries(KEYS, inner, max_size=3))),
        max_leaves=8)
    deep = st.builds(_deep, LEAVES, st.integers(20, 200), st.sampled_from(["list", "dict"]))
    return st.one_of(small, small, small, deep)


def _paths(doc, prefix=()):
    """Every (path, value) of a document's mappings and lists."""
    yield prefix, doc
    if isinstance(doc, dict):
        for k, v in doc.items():
            if k != "_tag":
                yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def _at(doc, path):
    for step in path:
        doc = doc[step]
    return doc


def _alike(value):
    """Another value of ``value``'s kind: a number for a number, a list of
    numbers (of any length) for a list, a word for a string."""
    if isinstance(value, bool):
        return st.booleans()
    if isinstance(value, (int, float)):
        return NUMBERS
    if isinstance(value, list):
        return st.lists(NUMBERS, max_size=9)
    if isinstance(value, str):
        return WORDS
    return junk()


@st.composite
def documents(draw):
    """A mutated copy of one of the project's scenes (or, rarely, junk)."""
    if draw(st.integers(0, 19)) == 0:
        return draw(junk())
    doc = json.loads(json.dumps(draw(st.sampled_from(BASES))))
    for _ in range(draw(st.integers(1, 4))):
        paths = [p for p, _ in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, key = _at(doc, path[:-1]), path[-1]
        action = draw(st.sampled_from(["replace", "like", "like", "like", "number", "delete",
                                       "add_key", "tag"]))
        if action == "like":  # a value of the same kind: what the loader lets through
            parent[key] = draw(_alike(parent[key]))
        elif action == "replace":
            parent[key] = draw(junk())
        elif action == "number":
            parent[key] = draw(NUMBERS)
        elif action == "delete":
            del parent[key]
        elif action == "add_key" and isinstance(parent, dict):
            parent[draw(KEYS)] = draw(junk())
        elif action == "tag" and isinstance(parent[key], dict):
            parent[key]["_tag"] = draw(TAGS)
    return doc


def to_yaml(value) -> str:
    """A document as YAML flow text (tags in front of their mappings)."""
    if isinstance(value, dict):
        tag = value.get("_tag")
        body = ", ".join(f"{json.dumps(str(k))}: {to_yaml(v)}" for k, v in value.items()
                         if k != "_tag")
        return (f"{tag} " if isinstance(tag, str) and tag else "") + "{" + body + "}"
    if isinstance(value, list):
        return "[" + ", ".join(to_yaml(v) for v in value) + "]"
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return json.dumps(value)


# -- the property ---------------------------------------------------------------------
class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang(f"no answer within {TIMEOUT_S} s")


def outcome(path: Path) -> str:
    """'loaded' or 'refused'; raises AssertionError for any other outcome
    (an exception other than ConfigError, a message of several lines or not
    naming the file, a hang)."""
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIMEOUT_S)
    try:
        read(path)
        return "loaded"
    except ConfigError as err:
        msg = str(err)
        assert "\n" not in msg, f"a message of several lines: {msg!r}"
        assert msg.startswith(f"{path}: "), f"the message does not name the file: {msg!r}"
        assert msg[len(str(path)) + 2:].strip(), f"no key or reason: {msg!r}"
        return "refused"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


# no shrinking: a failing document is printed as it was drawn (shrinking a
# nested document can take minutes)
@settings(max_examples=EXAMPLES, deadline=None, derandomize="FUZZ_RANDOM" not in os.environ,
          phases=[Phase.explicit, Phase.reuse, Phase.generate], database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(doc=documents())
def test_a_fuzzed_scenario_loads_or_is_refused_in_one_line(tmp_path, doc):
    f = tmp_path / "fuzzed.yaml"
    f.write_text(to_yaml(doc) + "\n")
    outcome(f)


def test_the_mutations_reach_both_outcomes_and_the_command_line_exits_2(tmp_path, capsys):
    """The generator is not vacuous: unchanged scenes load, a NaN is
    refused with one line, and the command line says so with exit 2."""
    good = tmp_path / "good.yaml"
    good.write_text(to_yaml(BASES[0]) + "\n")
    assert outcome(good) == "loaded"
    bad = tmp_path / "bad.yaml"
    doc = json.loads(json.dumps(BASES[0]))
    doc["duration"] = math.nan
    bad.write_text(to_yaml(doc) + "\n")
    assert outcome(bad) == "refused"
    assert main(["graph", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {bad}: duration")

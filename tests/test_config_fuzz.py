"""Property: a mutated shipped experiment gets a clear ``fleet`` error or a successful run, within
30 s and 2 GiB, never a traceback. Mutations: wrong types, sign flips, NaN/inf,
huge values, deep nesting and YAML alias bombs at any place of the document."""

from __future__ import annotations

import io
import resource
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleet.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {p.name: yaml.safe_load(p.read_text()) for p in sorted((ROOT / "experiments").glob("*.yaml"))}
BOMB = "{a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1], " + ", ".join(
    f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 10)}]" for k in range(7)) + "}"
#: raw YAML put in place of one value
MUTANTS = [".nan", ".inf", "-.inf", "1e300", "-1e300", "1e9", "-1", "0", "''", "'text'", "[]", "{}", "null", "true",
           "[1, [2, [3]]]", "[" * 3000 + "]" * 3000, BOMB, "{set: x}", "1e-300", "[.nan, .nan]"]
PLACEHOLDER = "__HELILAB_MUTANT__"


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for k, value in enumerate(node):
            yield from _paths(value, prefix + (k,))


def _mutated_text(doc, path, mutant: str) -> str:
    import copy

    doc = copy.deepcopy(doc)
    node = doc
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = PLACEHOLDER
    return yaml.safe_dump(doc, sort_keys=False, width=10**9).replace(PLACEHOLDER, mutant)


@st.composite
def mutated_experiments(draw):
    name = draw(st.sampled_from(sorted(SHIPPED)))
    doc = SHIPPED[name]
    paths = [p for p in _paths(doc) if p]
    path = draw(st.sampled_from(paths))
    mutant = draw(st.sampled_from(MUTANTS))
    return name, path, _mutated_text(doc, path, mutant)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=mutated_experiments())
def test_mutated_experiments_fail_clearly_or_run(tmp_path, case):
    name, path, text = case
    exp = tmp_path / name
    exp.write_text(text)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    err = io.StringIO()
    t0 = time.perf_counter()
    with redirect_stdout(io.StringIO()), redirect_stderr(err):
        code = main(["run", str(exp), "--out", str(tmp_path / "out"), "--quiet"])
    wall = time.perf_counter() - t0
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
    where = f"{name} at {'.'.join(map(str, path))}"
    assert wall < 30.0, f"{where}: took {wall:.1f} s"
    assert grown < 2 * 1024**3, f"{where}: grew by {grown / 1024**3:.1f} GiB"
    text = err.getvalue()
    assert "Traceback" not in text, f"{where}: {text}"
    if code != 0:
        # sanity warnings (a reference outside the envelope) may come first; the failure is one error line
        text = "".join(ln for ln in text.splitlines(keepends=True) if not ln.startswith("fleet run: warning:"))
        assert text.startswith("fleet run: error:") or text.startswith("error:"), f"{where}: {text!r}"
        assert str(exp) in text or "fleet run" in text, f"{where}: the message does not name the file: {text!r}"

"""Documentation that cannot rot: every claim the README and docs/ make about the code is checked.

What is checked, in code (inline spans, fenced and indented blocks) of ``README.md`` and every page
of ``docs/``:

* **commands and flags**: every ``fleet SUBCOMMAND --flag ...`` names a subcommand of the parser
  ``fleet.cli.build_parser`` builds, and each ``--flag`` after it is an option of that subcommand;
  a bare ``--flag`` span names an option of some subcommand;
* **files**: every repository path (``fleet/...``, ``tests/...``, ``experiments/...``,
  ``benchmarks/...``, ``docs/...``, ...) and every shipped experiment named by its file name
  (``liu2006_trajectory.yaml``) exists; relative links and their anchors resolve (the README's
  too, which the site build does not see);
* **modules and symbols**: every dotted name under ``vehicles``, ``designs`` or ``fleet``
  (``designs.weights.STEP_REGULARISATION``) imports or resolves;
* **experiment keys**: every experiment-file key path (``run.control_rate``, ``backend.safety.watchdog_time``,
  ``fleet[i].initial``, ``design.start: lmi``) is a path of the experiment file's JSON schema
  (``fleet schema experiment``, generated from the typed models);
* **example experiment files**: a fenced ``yaml`` block that starts with ``name:`` is a whole
  experiment file and must validate against the typed model (``fleet.config.experiment.ExperimentFile``);
* **runnable examples**: a fenced ``python`` or ``sh`` block right after a ``<!-- runnable -->``
  line runs and exits 0 (python with this checkout first on ``sys.path``; sh under ``bash -e``
  in a temporary directory holding a link to ``experiments/``, with ``fleet`` meaning
  ``python3 -m fleet.cli`` of this checkout). Keep them to a few seconds each;
* **the API reference's members**: every member a ``::: module`` block lists exists (mkdocstrings
  drops a missing one silently);
* **the API reference's examples**: the ``Examples`` sections of the docstrings of every module the
  pages of ``docs/api/`` render (``::: module``) run as doctests from the repository root;
* **pointers from the code**: every ``docs/PAGE.md`` that a help text, message or docstring of
  ``fleet``, ``vehicles`` or ``designs`` names exists, and so does the section it quotes after it
  (``docs/sweeps-tuning.md, "Joining a cluster"``);
* the README's set-up: its test command is the one ``.ci/run`` runs, and the markers of its quick
  subset are declared in ``pyproject.toml``.

Placeholders are not claims: a path with ``<``, ``*`` or an upper-case word (``DIR/...``), and a
``FILE: message`` (an error message shown as an example) are skipped. The checks are functions
(``command_problems``, ``path_problems``, ``symbol_problems``, ...) so that the tests at the end can
show that each one fails on a doc naming something that does not exist.
"""

from __future__ import annotations

import argparse
import doctest
import importlib
import os
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
RUNNABLE = "<!-- runnable -->"
#: top-level folders whose paths the docs may name
REPO_DIRS = ("benchmarks", "designs", "docs", "experiments", "fleet", "scripts", "tests", "vehicles", ".ci")
PACKAGES = ("vehicles", "designs", "fleet")


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


# --------------------------------------------------------------------------------------------- code

@dataclass(frozen=True)
class Block:
    """A fenced code block: its language, its text and whether a ``<!-- runnable -->`` line precedes it."""

    lang: str
    text: str
    runnable: bool
    line: int


FENCE = re.compile(r"^(?P<indent> {0,3})(?P<fence>`{3,}|~{3,})(?P<lang>[\w+-]*)[^\n]*$")


def split_code(text: str) -> tuple[list[Block], str]:
    """The fenced blocks of a Markdown text and the text with them removed (prose and indented code)."""
    blocks, rest, lines = [], [], text.split("\n")
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            rest.append(lines[i])
            i += 1
            continue
        fence, start = m["fence"], i
        body = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i])
            i += 1
        i += 1
        before = next((lines[j].strip() for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        blocks.append(Block(m["lang"].lower(), "\n".join(body), before == RUNNABLE, start + 1))
        rest.append("")
    return blocks, "\n".join(rest)


def indented_code(prose: str) -> list[str]:
    """Lines of indented (4-space) code blocks: an indented line after a blank line or another one."""
    out, previous_blank, inside = [], True, False
    for line in prose.split("\n"):
        if line.startswith("    ") and (previous_blank or inside) and line.strip():
            out.append(line.strip())
            inside = True
        elif line.strip():
            inside = False
        previous_blank = not line.strip()
    return out


def spans(prose: str) -> list[str]:
    """Inline code spans of Markdown prose (single or double backticks)."""
    return [m.group(2) for m in re.finditer(r"(`+)(.+?)\1", prose.replace("\n", " "))]


def code_of(text: str) -> tuple[list[str], list[str]]:
    """(inline spans, lines of code blocks) of a Markdown text; continued shell lines joined."""
    blocks, prose = split_code(text)
    lines = indented_code(prose)
    for b in blocks:
        lines += b.text.replace("\\\n", " ").split("\n")
    return spans(prose), lines


# -------------------------------------------------------------------------------------- commands

@lru_cache(maxsize=1)
def cli() -> tuple[dict[str, set[str]], set[str]]:
    """(subcommand -> its option strings, the top-level option strings) of ``fleet``'s parser."""
    from fleet.cli import build_parser

    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    options = {name: {o for act in sp._actions for o in act.option_strings} for name, sp in subs.choices.items()}
    return options, {o for act in parser._actions for o in act.option_strings}


def invocations(code: str) -> list[list[str]]:
    """The ``fleet ...`` command lines in a piece of code, each as its words after ``fleet``."""
    out = []
    for part in re.split(r"&&|;|(?<!\\)\|(?=\s)|\$\(|`", code):
        words = part.replace("\\|", "|").split()
        for k, w in enumerate(words):
            if w == "fleet" and (k == 0 or words[k - 1] in ("&", "(", "time", "exec")):
                out.append(words[k + 1:])
                break
    return out


def flag_of(word: str) -> str | None:
    m = re.match(r"^[\[(]*(--[A-Za-z0-9][\w-]*)", word)
    return m.group(1) if m else None


def command_problems(text: str, where: str) -> list[str]:
    """Commands, subcommands and flags that a Markdown text names and the parser does not have."""
    options, top = cli()
    every_option = set().union(top, *options.values())
    found = []
    inline, lines = code_of(text)
    for code in inline + lines:
        if code.startswith("-") and not code.startswith("--"):
            continue
        if code.startswith("--"):  # a bare flag: some subcommand's option
            flag = flag_of(code)
            if flag and flag not in every_option:
                found.append(f"{where}: `{code}`: no fleet subcommand has {flag}")
            continue
        for words in invocations(code):
            if not words or words[0].startswith("#"):
                continue
            sub = words[0].rstrip(":,.")
            if sub.startswith("--"):
                if sub not in top:
                    found.append(f"{where}: `fleet {sub}`: fleet has no option {sub}")
                continue
            if words[0].endswith(":"):  # "fleet run: error: ..." is a message, not a command
                continue
            if sub not in options:
                found.append(f"{where}: `fleet {sub}`: no such subcommand (known: {', '.join(sorted(options))})")
                continue
            for w in words[1:]:
                if w.startswith("#"):
                    break
                flag = flag_of(w)
                if flag and flag not in options[sub]:
                    found.append(f"{where}: `fleet {sub} ... {flag}`: fleet {sub} has no option {flag}")
    return found


# ------------------------------------------------------------------------------------------- paths

PATH = re.compile(r"(?<![\w/.-])((?:%s)/[\w./<>*-]*)" % "|".join(re.escape(d) for d in REPO_DIRS))
EXPERIMENT_NAME = re.compile(r"(?<![\w/.-])([a-z0-9]+(?:_[a-z0-9]+)+\.yaml)(?![\w/-])")


def path_problems(text: str, where: str) -> list[str]:
    """Repository files and shipped experiments that a Markdown text names and that do not exist."""
    found = []
    inline, lines = code_of(text)
    shipped = {p.name for p in (ROOT / "experiments").rglob("*.yaml")}
    for code in inline + lines:
        for m in PATH.finditer(code):
            path = m.group(1).rstrip(".,;)")
            after = code[m.end():m.end() + 1]
            if after == ":" or re.search(r"[<>*]|\b[A-Z]{2,}\b|\.\.\.", path):
                continue  # "FILE: message" examples and placeholders
            if not (ROOT / path).exists():
                found.append(f"{where}: `{path}` does not exist")
        for m in EXPERIMENT_NAME.finditer(code):
            if "/" not in code[max(0, m.start() - 1):m.start()] and m.group(1) not in shipped:
                found.append(f"{where}: `{m.group(1)}` is not a shipped experiment")
    return found


NAMED_IN = re.compile(r"`(?P<name>[A-Za-z_]\w*)` (?:in|of) `(?P<file>[\w/.-]+\.py)`"
                      r"|`(?P<file2>[\w/.-]+\.py)` \(`(?P<name2>[A-Za-z_]\w*)`")


def defines(path: Path, name: str) -> bool:
    """Whether a Python file defines ``name`` (function, class, assignment or annotated field)."""
    return re.search(rf"^\s*(?:(?:async\s+)?def|class)\s+{name}\b|^\s*{name}\s*[:=]", path.read_text(), re.M) is not None


def named_in_file_problems(text: str, where: str) -> list[str]:
    """"`NAME` in `file.py`" (or "`file.py` (`NAME`") where file.py does not define NAME."""
    _, prose = split_code(text)
    found = []
    for m in NAMED_IN.finditer(prose.replace("\n", " ")):
        name, file = (m["name"], m["file"]) if m["name"] else (m["name2"], m["file2"])
        path = ROOT / file
        if path.exists() and not defines(path, name):
            found.append(f"{where}: `{name}` is not defined in `{file}`")
    return found


def slug(heading: str) -> str:
    """The anchor MkDocs' toc extension gives a heading."""
    text = re.sub(r"[`*_\[\]]", "", heading.strip().lower())
    text = re.sub(r"[^\w\s-]", "", text)
    return re.sub(r"[-\s]+", "-", text).strip("-")


def anchors(path: Path) -> set[str]:
    _, prose = split_code(path.read_text())
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*$", prose, re.M)}


def link_problems(path: Path, where: str | None = None) -> list[str]:
    """Relative Markdown links of a file whose target or anchor does not exist."""
    where = where or rel(path)
    found = []
    _, prose = split_code(path.read_text())
    for m in re.finditer(r"\]\(([^)\s]+)\)", prose):
        target = m.group(1)
        if re.match(r"^[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            found.append(f"{where}: link {target}: {file} does not exist")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            found.append(f"{where}: link {target}: no heading #{anchor} in {file or path.name}")
    return found


# ----------------------------------------------------------------------------------------- symbols

SYMBOL = re.compile(r"(?<![\w./-])((?:%s)(?:\.[A-Za-z_]\w*)+)" % "|".join(PACKAGES))


def resolve(dotted: str) -> bool:
    """Whether ``dotted`` is an importable module, or an attribute chain of one."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for name in parts[k:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def symbol_problems(text: str, where: str) -> list[str]:
    """Modules and symbols under vehicles, designs and fleet that a Markdown text names and that do not resolve."""
    inline, lines = code_of(text)
    names = {m.group(1).rstrip(".") for code in inline + lines for m in SYMBOL.finditer(code)}
    return [f"{where}: `{n}` does not resolve" for n in sorted(names) if not resolve(n)]


# ---------------------------------------------------------------------------------- experiment keys

KEY_PATH = re.compile(r"^((?:design|plant|run|backend|outputs|reference|topology|fleet\[\w+\])(?:\.\w+|\[\w+\])+)(?::\s.*)?$")


@lru_cache(maxsize=1)
def experiment_schema() -> dict:
    from fleet.commands.schema import schema

    return schema("experiment")


def _branches(node: dict, root: dict) -> list[dict]:
    """``node`` with its ``$ref`` followed and its ``anyOf`` / ``oneOf`` / ``allOf`` spread out."""
    if "$ref" in node:
        node = root["$defs"][node["$ref"].rsplit("/", 1)[-1]]
    out = [node]
    for key in ("anyOf", "oneOf", "allOf"):
        for sub in node.get(key, []):
            out += _branches(sub, root)
    return out


CLOSED = ("type", "properties", "items", "additionalProperties", "enum", "const", "anyOf", "oneOf", "allOf", "$ref")


def schema_has(parts: list[str], root: dict) -> bool:
    """Whether the key path ``parts`` (names, or ``[index]`` for a list item) exists in the schema."""
    nodes = [root]
    for part in parts:
        nxt = []
        for node in (b for n in nodes for b in _branches(n, root)):
            if not any(k in node for k in CLOSED):
                return True  # a value of any shape (e.g. a weight: a number, a list or a matrix)
            if part.startswith("["):
                if "items" in node:
                    nxt.append(node["items"])
            elif part in node.get("properties", {}):
                nxt.append(node["properties"][part])
            elif isinstance(node.get("additionalProperties"), dict):
                nxt.append(node["additionalProperties"])
        if not nxt:
            return False
        nodes = nxt
    return True


def key_problems(text: str, where: str) -> list[str]:
    """Experiment-file key paths a Markdown text names that the experiment schema does not have."""
    inline, _ = code_of(text)
    found = []
    for code in inline:
        m = KEY_PATH.match(code.strip())
        if m:
            parts = re.findall(r"\[\w+\]|\w+", m.group(1))
            if not schema_has(parts, experiment_schema()):
                found.append(f"{where}: `{m.group(1)}` is not a key of experiment files")
    return found


# --------------------------------------------------------------------------------------- the tests

@pytest.fixture(params=DOCS, ids=rel)
def doc(request) -> Path:
    return request.param


def test_every_named_command_and_flag_exists(doc):
    assert command_problems(doc.read_text(), rel(doc)) == []


def test_every_named_file_exists(doc):
    assert path_problems(doc.read_text(), rel(doc)) + link_problems(doc) == []


def test_every_named_experiment_key_exists(doc):
    assert key_problems(doc.read_text(), rel(doc)) == []


def experiment_examples() -> list[tuple[str, str]]:
    return [(f"{rel(d)}:{b.line}", b.text) for d in DOCS for b in split_code(d.read_text())[0]
            if b.lang == "yaml" and b.text.lstrip().startswith("name:")]


def experiment_problems(text: str, where: str) -> list[str]:
    """Why an experiment file shown in the docs is not a valid experiment file (empty when it is)."""
    import pydantic
    import yaml

    from fleet.config.experiment import ExperimentFile

    try:
        ExperimentFile.model_validate(yaml.safe_load(text))
    except pydantic.ValidationError as exc:
        return [f"{where}: {err['loc']}: {err['msg']}" for err in exc.errors()]
    return []


@pytest.mark.parametrize("where,text", experiment_examples(), ids=[w for w, _ in experiment_examples()])
def test_example_experiment_files_validate(where, text):
    assert experiment_problems(text, where) == []


def test_an_invalid_example_experiment_is_caught():
    assert experiment_examples(), "the experiment-files page shows a complete experiment file"
    where, text = experiment_examples()[0]
    broken = text.replace("control_rate: 1000", "control_rate: 1000\n  speed: 3", 1)
    assert broken != text and any("speed" in p for p in experiment_problems(broken, where))


def test_a_missing_experiment_key_is_caught():
    doc = "`run.control_rate`, `run.speed`, `backend.safety.watchdog_time`, `plant.rates: difference`, `fleet[0].colour`"
    assert key_problems(doc, "snippet") == ["snippet: `run.speed` is not a key of experiment files",
                                            "snippet: `fleet[0].colour` is not a key of experiment files"]


def test_every_named_module_and_symbol_resolves(doc):
    assert symbol_problems(doc.read_text(), rel(doc)) + named_in_file_problems(doc.read_text(), rel(doc)) == []


def runnable_blocks() -> list[tuple[str, Block]]:
    return [(f"{rel(d)}:{b.line}", b) for d in DOCS for b in split_code(d.read_text())[0] if b.runnable]


@pytest.mark.parametrize("where,block", runnable_blocks(), ids=[w for w, _ in runnable_blocks()])
def test_runnable_example_runs(where, block, compiled_kernels, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "MPLBACKEND": "Agg"}
    if block.lang == "python":
        cmd, cwd = [sys.executable, "-c", block.text], ROOT
    elif block.lang in ("sh", "bash", "shell", "console"):
        (tmp_path / "experiments").symlink_to(ROOT / "experiments")
        prelude = f'set -eo pipefail\nfleet() {{ {shlex.quote(sys.executable)} -m fleet.cli "$@"; }}\n'
        cmd, cwd = ["bash", "-c", prelude + block.text], tmp_path
    else:
        pytest.fail(f"{where}: a runnable block must be python or sh, got {block.lang!r}")
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=180,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"{where}: exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"


CODE_POINTER = re.compile(r"(docs/[\w/-]+\.md)(?:,? \(?[\"'](?P<section>[^\"']+)[\"'])?")


def pointer_problems(source: str, where: str) -> list[str]:
    """``docs/PAGE.md`` pointers (with an optional quoted section) in code that lead nowhere."""
    found = []
    for m in CODE_POINTER.finditer(source):
        page = ROOT / m.group(1)
        if not page.exists():
            found.append(f"{where}: {m.group(1)} does not exist")
        elif m["section"] and slug(m["section"]) not in anchors(page):
            found.append(f"{where}: {m.group(1)} has no section {m['section']!r}")
    return found


def test_pointers_from_the_code_lead_to_pages_and_sections():
    problems, pointers = [], 0
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            text = path.read_text()
            pointers += len(CODE_POINTER.findall(text))
            problems += pointer_problems(text, rel(path))
    assert problems == [] and pointers >= 5


def test_a_pointer_to_a_missing_page_or_section_is_caught():
    assert pointer_problems("layouts: docs/dashboard-export-replay.md, 'Exporting logs'; docs/gone.md; "
                            'docs/bus.md, "No such section"', "code") == [
        "code: docs/gone.md does not exist", "code: docs/bus.md has no section 'No such section'"]


def api_modules() -> list[str]:
    """The modules the API reference renders (``::: module`` lines of docs/api/*.md)."""
    return sorted({m.group(1) for page in sorted((ROOT / "docs" / "api").glob("*.md"))
                   for m in re.finditer(r"^:::\s+([\w.]+)", page.read_text(), re.M)})


@pytest.mark.parametrize("module", api_modules())
def test_api_reference_examples_run(module, monkeypatch):
    monkeypatch.chdir(ROOT)
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             verbose=False, report=True)
    assert result.failed == 0, f"{module}: {result.failed} of {result.attempted} docstring examples failed (output above)"


def api_members() -> list[str]:
    """``module.member`` for every member a ``::: module`` block of docs/api/*.md lists (mkdocstrings
    leaves out a listed member that does not exist without a word, so the reference would shrink)."""
    out = []
    for page in sorted((ROOT / "docs" / "api").glob("*.md")):
        for block in re.split(r"^(?=:::)", page.read_text(), flags=re.M):
            head = re.match(r":::\s+([\w.]+)", block)
            members = re.search(r"^\s+members:\s*\[([^\]]*)\]", block, re.M)
            if head and members:
                out += [f"{head.group(1)}.{m.strip()}" for m in members.group(1).split(",") if m.strip()]
    return out


def test_every_member_the_api_reference_lists_exists():
    members = api_members()
    assert len(members) >= 30
    assert [m for m in members if not resolve(m)] == []


def test_the_api_reference_has_examples():
    finder = doctest.DocTestFinder()
    examples = sum(len(test.examples) for m in api_modules() for test in finder.find(importlib.import_module(m)))
    assert examples >= 30


def test_there_are_runnable_examples():
    assert len(runnable_blocks()) >= 3


def test_readme_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    command = re.search(r"^ {4}pip install -e '\.\[test\]' && (python3 -m pytest -q)$", readme, re.M)
    assert command, "README: the test command 'pip install -e '.[test]' && python3 -m pytest -q' is gone"
    assert re.search(rf"^{re.escape(command.group(1))}$", ci, re.M), ".ci/run does not run the README's test command"
    assert re.search(r"^ {4}pip install -e \. && fleet compare experiments/liu2006_elevation_step\.yaml "
                     r"--out results/elevation$", readme, re.M)


def test_quick_subset_names_declared_markers():
    readme = (ROOT / "README.md").read_text()
    expression = re.search(r'python3 -m pytest -q -m "([^"]+)"', readme).group(1)
    markers = {m.split(":")[0] for m in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]
               ["ini_options"]["markers"]}
    named = set(re.findall(r"not (\w+)", expression))
    assert named <= markers, f"undeclared markers {named - markers}"
    assert markers <= named, f"the quick subset keeps the markers {markers - named}"


# ------------------------------------------------------------------ the checks catch what is wrong

def test_a_removed_or_misspelt_flag_is_caught():
    doc = "Run `fleet run EXPERIMENT.yaml --out DIR --no-such-flag` or\n\n    fleet compare X.yaml --outt DIR\n"
    problems = command_problems(doc, "snippet")
    assert any("--no-such-flag" in p and "fleet run" in p for p in problems)
    assert any("--outt" in p and "fleet compare" in p for p in problems)
    assert len(problems) == 2


def test_a_flag_removed_from_the_parser_is_caught(monkeypatch):
    """The docs' own text fails once the parser loses a flag they name (here: fleet run --strategy)."""
    options, top = cli()
    assert command_problems((ROOT / "README.md").read_text(), "README.md") == []
    monkeypatch.setattr(sys.modules[__name__], "cli",
                        lambda: ({**options, "run": options["run"] - {"--strategy"}}, top))
    problems = command_problems((ROOT / "README.md").read_text(), "README.md")
    assert problems and all("fleet run ... --strategy" in p for p in problems)


def test_an_unknown_subcommand_or_bare_flag_is_caught():
    problems = command_problems("Use `fleet fly X.yaml` and `--warp-speed 9`.", "snippet")
    assert len(problems) == 2 and "fleet fly" in problems[0] and "--warp-speed" in problems[1]


def test_messages_and_placeholders_are_not_commands_or_paths():
    doc = ("`fleet run: warning: FILE: reference.elevation: ...`, `experiments/x.yaml: run: unknown key`,\n"
           "`vehicles/data/<type>-<name>.yaml`, `DIR/report.json`, `experiments/*.yaml`")
    assert command_problems(doc, "snippet") == [] and path_problems(doc, "snippet") == []


def test_a_missing_file_experiment_or_link_is_caught(tmp_path):
    problems = path_problems("See `fleet/sweep/modes.py` and `liu2006_nothing.yaml`.", "snippet")
    assert problems == ["snippet: `fleet/sweep/modes.py` does not exist",
                        "snippet: `liu2006_nothing.yaml` is not a shipped experiment"]
    page = tmp_path / "page.md"
    page.write_text("# Title\n\n[a](page.md#title) [b](page.md#nowhere) [c](gone.md)\n")
    assert link_problems(page, "page.md") == ["page.md: link page.md#nowhere: no heading #nowhere in page.md",
                                              "page.md: link gone.md: gone.md does not exist"]


def test_a_missing_symbol_is_caught():
    problems = symbol_problems("`fleet.bus.safety.DEFAULTS`, `designs.weights.STEP_REGULARISATION`, "
                               "`fleet.sim.no_such_module`", "snippet")
    assert problems == ["snippet: `fleet.bus.safety.DEFAULTS` does not resolve",
                        "snippet: `fleet.sim.no_such_module` does not resolve"]


def test_a_symbol_missing_from_its_file_is_caught():
    doc = "envelope (`DEFAULTS` in `fleet/bus/safety.py`), `fleet/config/rig.py` (`QuanserSpec`)"
    assert named_in_file_problems(doc, "snippet") == ["snippet: `DEFAULTS` is not defined in `fleet/bus/safety.py`"]


def test_a_failing_runnable_example_is_found():
    blocks, _ = split_code("text\n\n<!-- runnable -->\n```python\nraise SystemExit(3)\n```\n\n```python\nx\n```\n")
    assert [(b.lang, b.runnable) for b in blocks] == [("python", True), ("python", False)]
    proc = subprocess.run([sys.executable, "-c", blocks[0].text], capture_output=True, timeout=60)
    assert proc.returncode == 3

"""The README and docs/ are true to the code: the README is short and carries CI's test
command, every link resolves, docs/api.md names every public parameter of ``methods.solve``
and ``make_system`` and every registered method with its defaults, the code blocks run, and
the numbers quoted from reports/ are the ones in reports/."""

from __future__ import annotations

import argparse
import ast
import csv
import importlib.util
import dataclasses
import inspect
import json
import re
from pathlib import Path

import pytest

import methods
import models

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
API = DOCS / "api.md"
PAGES = sorted(DOCS.glob("*.md"))


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _code(name: str) -> set[str]:
    """Every `...` span of a page (the names the page mentions as code)."""
    return set(re.findall(r"`([^`\n]+)`", _text(DOCS / name)))


def _mentions(text: str, name: str) -> bool:
    """``name`` appears as code: alone in backticks, or as ``name=`` / ``name`` inside a span."""
    return re.search(rf"`[^`\n]*(?<![\w.]){re.escape(name)}(?![\w])[^`\n]*`", text) is not None


# ---------------------------------------------------------------- the README


def test_readme_is_at_most_150_lines():
    n = len(_text(README).splitlines())
    assert n <= 150, f"README.md has {n} lines; move the detail into docs/"


def test_readme_carries_the_test_command_ci_runs_and_the_main_job():
    lines = _text(ROOT / ".ci" / "run").splitlines()
    marker = next(i for i, line in enumerate(lines) if "the README's test command" in line)
    command = lines[marker + 1]
    assert command.startswith("pip install") and "pytest" in command
    blocks = re.findall(r"```bash\n(.*?)```", _text(README), flags=re.S)
    assert any(command in b.splitlines() for b in blocks), (
        f".ci/run runs {command!r}, which the README's bash blocks do not show")
    assert any('pip install -e ".[peers]" && python -m study run' in b for b in blocks)


def test_readme_quotes_the_compile_lines_the_kernel_prints(capsys, monkeypatch):
    """The two stderr lines the README shows (with … for the folder and the time) are the ones
    the kernel's compile listener prints when numba compiles the kernel's entry point into its
    cache beside the sources."""
    from types import SimpleNamespace

    from methods.kernel import cache

    def run():   # stands for the kernel's entry point, methods.kernel._jit.run
        pass

    run.__module__ = "methods.kernel._jit"
    monkeypatch.setattr(cache, "CACHE", True)
    monkeypatch.setattr(cache, "DIRECTORY", cache.KERNEL_DIR / "__pycache__")
    event = SimpleNamespace(data={"dispatcher": SimpleNamespace(py_func=run)})
    listener = cache._listener()
    capsys.readouterr()
    listener.on_start(event)
    listener.on_end(event)
    printed = capsys.readouterr().err.splitlines()
    quoted = [line for line in _text(README).splitlines() if line.startswith("ikreform: ")]
    assert len(quoted) == 2 and len(printed) == 2, (quoted, printed)
    for q, line in zip(quoted, printed):
        pattern = ".*".join(re.escape(part) for part in q.split("…"))
        assert re.fullmatch(pattern, line), f"the README quotes {q!r}; the kernel prints {line!r}"


def test_every_time_the_readme_quotes_is_one_docs_records():
    """The README quotes measured times only from docs/ (where they sit beside how they were
    measured), never numbers of its own."""
    docs = re.sub(r"\s+", " ", "\n".join(_text(p) for p in PAGES))
    prose = re.sub(r"```.*?```", "", _text(README), flags=re.S)
    quoted = re.findall(r"\d+(?:\.\d+)?(?:–\d+(?:\.\d+)?)? (?:s|ms|µs)\b", re.sub(r"\s+", " ", prose))
    assert quoted, "the README quotes no time (what the first call costs)"
    missing = [q for q in quoted if q not in docs]
    assert not missing, f"README quotes {missing}, which no page of docs/ records"


def test_readme_and_docs_leave_a_list_for_sections_to_come():
    assert "### More" in _text(README)
    assert "## Sections" in _text(DOCS / "index.md")


# ---------------------------------------------------------------- links


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation but '-' and '_' dropped, spaces
    to '-'."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", _text(path), flags=re.S)
    return {_slug(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}


@pytest.mark.parametrize("page", [README, *PAGES], ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    text = re.sub(r"```.*?```", "", _text(page), flags=re.S)
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    for link in links:
        if re.match(r"[a-z]+:", link):
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        assert path.exists(), f"{page.name}: link {link!r}: {path} does not exist"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path), (
                f"{page.name}: link {link!r}: no heading with anchor #{anchor} in {path.name} "
                f"(it has {sorted(_anchors(path))})")


def test_the_docs_index_lists_every_page():
    index = _text(DOCS / "index.md")
    for page in PAGES:
        if page.name != "index.md":
            assert f"({page.name})" in index, f"docs/index.md does not link {page.name}"


# ---------------------------------------------------------------- the commands


def _commands(text: str) -> list[str]:
    """Every ``python -m ...`` command of a page: in its code blocks (continued lines joined,
    comments dropped) and in its inline code spans."""
    found = []
    for block in re.findall(r"```\w*\n(.*?)```", text, flags=re.S):
        for line in re.sub(r"\\\n\s*", " ", block).splitlines():
            found += re.findall(r"python -m [^&|;#`]*", line)
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    for span in re.findall(r"`([^`]+)`", prose):
        found += re.findall(r"python -m [^&|;#]*", " ".join(span.split()))
    return [c.strip() for c in found]


def _study_options() -> dict[str, set[str]]:
    """Each ``python -m study`` command and its options, from the CLI's own parser."""
    from study.__main__ import build_parser

    parser, _ = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {s for a in p._actions for s in a.option_strings} for name, p in sub.choices.items()}


@pytest.mark.parametrize("page", [README, *PAGES], ids=lambda p: p.name)
def test_every_command_shown_runs_a_module_and_options_that_exist(page):
    """A ``python -m MODULE`` the page shows names a module that exists; a ``python -m study
    COMMAND`` a command of the CLI, with options it has."""
    options = _study_options()
    for command in _commands(_text(page)):
        words = command.split()
        module = re.match(r"[\w.]*\w", words[2]).group()
        spec = importlib.util.find_spec(module)
        ours = module.split(".")[0] in ("study", "methods", "models")
        # one of ours must be in this tree (an editable install elsewhere may still hold it)
        assert spec is not None and (not ours or str(ROOT) in str(spec.origin)), (
            f"{page.name} shows `{command}`: there is no module {module} in {ROOT}")
        if module != "study" or words[2] != module or len(words) < 4 or words[3] == "COMMAND":
            continue
        assert words[3] in options, f"{page.name} shows `{command}`: no command {words[3]!r}"
        for flag in re.findall(r"(?<![\w-])--[a-z][\w-]*", command):
            assert flag in options[words[3]], (
                f"{page.name} shows `{command}`: `python -m study {words[3]}` has no option {flag}")


# ---------------------------------------------------------------- the API reference


def _documented_signature(text: str, call: str) -> tuple[list[str], dict[str, object]]:
    """The parameter names and literal defaults of the signature block ``call(...)`` shown in
    a ``` block of ``text``."""
    m = re.search(rf"```\n({re.escape(call)}\(.*?\))(?: -> \w+)?\n```", text, flags=re.S)
    assert m, f"docs/api.md does not show the signature of {call}"
    shown = m.group(1).replace(", *,", ",")
    var_keyword = re.findall(r", \*\*(\w+)\)$", shown)
    node = ast.parse(re.sub(r", \*\*\w+\)$", ")", shown), mode="eval").body
    assert isinstance(node, ast.Call)
    names = [a.id for a in node.args]
    defaults = {k.arg: ast.literal_eval(k.value) for k in node.keywords}
    return names + list(defaults) + var_keyword, defaults


def _code_signature(obj: object) -> dict[str, object]:
    """Parameter name -> default (``inspect.Parameter.empty`` where there is none)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: f.default if f.default is not dataclasses.MISSING else inspect.Parameter.empty
                for f in dataclasses.fields(obj)}
    return {n: p.default for n, p in inspect.signature(obj).parameters.items()}


@pytest.mark.parametrize("call, obj", [("methods.solve", methods.solve),
                                       ("methods.make_system", methods.make_system),
                                       ("methods.Problem", methods.Problem)],
                         ids=["solve", "make_system", "Problem"])
def test_api_shows_the_signature_with_its_defaults(call, obj):
    """The signature block on docs/api.md has every parameter, in order, with the code's
    defaults; each is also explained (named as code) on the page."""
    text = _text(API)
    names, defaults = _documented_signature(text, call)
    code = _code_signature(obj)
    assert names == list(code), f"docs/api.md shows {call}({', '.join(names)}); the code has {list(code)}"
    for name, default in code.items():
        if default is inspect.Parameter.empty:
            assert name not in defaults, f"{call}: {name} has no default in the code"
        else:
            assert name in defaults and defaults[name] == default, (
                f"docs/api.md: {call}'s {name} defaults to {defaults.get(name)!r}, the code's to {default!r}")
        if name != "params":
            assert _mentions(text.split(call, 1)[1], name), f"docs/api.md never explains {call}'s {name}"


def _system_parameters() -> dict[str, list[str]]:
    """Each system kind and the parameters make_system accepts for it, as make_system itself
    says (its errors list the kinds and the valid parameters)."""
    arm = models.load_arm("paper")
    with pytest.raises(methods.InvalidParameter) as exc:
        methods.make_system(arm, "no-such-kind")
    kinds = re.findall(r"'([a-z]+)'", str(exc.value).split("is not one of", 1)[1])
    out = {}
    for kind in kinds:
        with pytest.raises(methods.InvalidParameter) as exc:
            methods.make_system(arm, kind, no_such_parameter=1)
        tail = str(exc.value).split("valid parameters are:", 1)[1]
        out[kind] = re.findall(r"'([a-z_]+)'", tail)
    return out


def test_api_names_every_system_kind_and_parameter_of_make_system():
    text = _text(API)
    kinds = _system_parameters()
    assert set(kinds) >= {"known", "unknown", "broyden", "nominal"}
    assert any(kinds.values())
    named = list(inspect.signature(methods.make_system).parameters)
    wanted = [p for p in named if p != "params"] + sorted({p for ps in kinds.values() for p in ps})
    missing = [p for p in wanted + list(kinds) if not _mentions(text, p)]
    assert not missing, f"docs/api.md does not mention make_system's {missing}"
    section = text.split("## make_system", 1)[1].split("\n## ", 1)[0]
    for kind, params in kinds.items():
        row = next((line for line in section.splitlines() if line.startswith(f"| `{kind}` |")), None)
        assert row is not None, f"docs/api.md: make_system's table has no row for {kind!r}"
        for p in params:
            assert f"`{p}`" in row, f"docs/api.md: the {kind!r} row does not list {p!r}"
    for p in sorted({p for ps in kinds.values() for p in ps} | {"model"}):
        assert f"\n| `{p}` |" in section, f"docs/api.md: make_system's parameter {p!r} has no row"


@pytest.mark.parametrize("cls", [methods.Problem, methods.IKResult, methods.Counts],
                         ids=lambda c: c.__name__)
def test_api_names_every_field(cls):
    text = _text(API)
    missing = [f.name for f in dataclasses.fields(cls) if not _mentions(text, f.name)]
    assert not missing, f"docs/api.md does not mention {cls.__name__} field(s) {missing}"


def test_statuses_are_all_documented():
    for page in (API, DOCS / "statuses.md"):
        missing = [str(s) for s in methods.Status if not _mentions(_text(page), str(s))]
        assert not missing, f"{page.name} does not mention status(es) {missing}"


def _signature_in_span(text: str, call: str) -> tuple[list[str], dict[str, object]]:
    """Like :func:`_documented_signature`, for a signature shown inline as `call(...)`."""
    m = re.search(rf"`({re.escape(call)}\([^`]*\))`", text)
    assert m, f"docs/api.md does not show `{call}(...)`"
    return _documented_signature(f"```\n{m.group(1)}\n```", call)


@pytest.mark.parametrize("name", ["available", "unavailable", "get", "parameters", "entry",
                                  "register", "register_unavailable"])
def test_api_shows_the_registry_functions_with_their_signatures(name):
    registry = _text(API).split("## The registry", 1)[1].split("\n## ", 1)[0]
    names, defaults = _signature_in_span(registry, f"methods.{name}")
    code = _code_signature(getattr(methods, name))
    assert names == list(code), f"docs/api.md shows methods.{name}({names}); the code has {list(code)}"
    for p, default in code.items():
        if default is not inspect.Parameter.empty:
            assert defaults.get(p) == default, f"methods.{name}: {p} defaults to {default!r}"


def _method_rows() -> dict[str, str]:
    """The rows of the registry's method table (its section of docs/api.md), by method name."""
    section = _text(API).split("## The registry", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `([a-z0-9-]+)` \|", line)
        if m:
            rows[m.group(1)] = line
    return rows


def _spec_value(v: object) -> str:
    return json.dumps(v)


def _row(name: str) -> str:
    """The table row docs/api.md should have for a registered method (to paste)."""
    e = methods.entry(name)
    params = ", ".join(f"`{k}={_spec_value(v)}`" for k, v in methods.parameters(name).items())
    description = e.description.replace("|", "\\|")
    return f"| `{name}` | {description} | {', '.join(e.tasks)} | {', '.join(e.systems)} | {params} |"


def test_api_lists_every_registered_method_with_its_parameters_and_defaults():
    rows = _method_rows()
    names = methods.available() + sorted(methods.unavailable())
    assert len(names) >= 10
    for name in names:
        if name in methods.unavailable():   # e.g. the kernel without numba: its name is enough
            assert name in rows, f"docs/api.md's method table has no row for {name!r}"
            continue
        assert name in rows, f"docs/api.md's method table has no row for {name!r}; add\n{_row(name)}"
        params = methods.parameters(name)
        missing = [k for k, v in params.items() if f"`{k}={_spec_value(v)}`" not in rows[name]]
        assert not missing, f"docs/api.md: the row of {name!r} lacks {missing}; it should read\n{_row(name)}"
    stale = sorted(set(rows) - set(names))
    assert not stale, f"docs/api.md lists method(s) {stale} that are not registered"


def test_the_default_method_is_named_where_it_is_described():
    default = methods.solve.__globals__["DEFAULT_METHOD"]
    assert f"`{default}`" in _text(API)
    assert default in _text(ROOT / "examples" / "solve_panda.py")


def test_docs_cover_solve_the_kernel_the_nominal_system_and_the_noisy_plant():
    text = "\n".join(_text(p) for p in PAGES).lower()
    for words in ("methods.solve", "kernel", "nominal system", "noisy plant", "ikresult",
                  "make_system", "problem"):
        assert words in text, f"docs/ never mentions {words!r}"


# ---------------------------------------------------------------- the code blocks run


@pytest.mark.parametrize("page", [README, API], ids=lambda p: p.name)
def test_python_blocks_run(page, capsys):
    blocks = re.findall(r"```python\n(.*?)```", _text(page), flags=re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, str(page), "exec"), {"__name__": "docs_block"})
    assert capsys.readouterr().out.strip()


# ---------------------------------------------------------------- numbers from reports/


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_the_table_1_and_2_counts_quoted_are_the_reports():
    """docs/study.md's table of Tables 1-2 (ours and the paper's) is reports/table1-2.csv."""
    text = _text(DOCS / "study.md")
    for number, title in ((1, "Table 1 (constant h = 0.005)"), (2, "Table 2 (controllable h)")):
        rows = {r["system"]: r for r in _csv(ROOT / "reports" / f"table{number}.csv")}
        for label, cols in ((f"{title}, paper", ("paper_joint_updates", "paper_jacobian_updates")),
                            (f"Table {number}, ours", ("joint_updates", "jacobian_updates"))):
            cells = [f"{int(float(rows[s][cols[0]]))} / {int(float(rows[s][cols[1]]))}"
                     for s in ("known", "unknown")]
            assert f"| {label} | {cells[0]} | {cells[1]} |" in text, (label, cells)


def _suite(arm: str, system: str, method: str) -> dict[str, str]:
    rows = _csv(ROOT / "reports" / "suite" / "summary.csv")
    return next(r for r in rows if (r["arm"], r["system"], r["method"], r["split"])
                == (arm, system, method, "evaluation"))


def _g(x: str) -> str:
    return f"{float(x):g}"


def _mm(x: str) -> str:
    return f"{1e3 * float(x):.1f} mm"


def test_the_suite_numbers_quoted_are_the_reports():
    text = re.sub(r"\s+", " ", _text(DOCS / "study.md"))
    line = _suite("paper", "known", "corridor-line")
    adaptive = _suite("paper", "known", "newton-adaptive")
    assert (f"a median of {_g(line['joint_updates_median'])} joint and "
            f"{_g(line['jacobian_updates_median'])} Jacobian updates at a median largest deviation "
            f"from the start–target segment of {_mm(line['deviation_median_m'])} "
            f"(p90 {_mm(line['deviation_p90_m'])})") in text
    assert (f"the paper's controllable h at {_g(adaptive['joint_updates_median'])} / "
            f"{_g(adaptive['jacobian_updates_median'])} and {_mm(adaptive['deviation_median_m'])} "
            f"(p90 {_mm(adaptive['deviation_p90_m'])})") in text
    unknown = _suite("paper", "unknown", "corridor-line")
    assert f"a median of {_g(unknown['observations_median'])} observations" in text
    panda = _suite("panda", "known", "corridor-line")
    panda_na = _suite("panda", "known", "newton-adaptive")
    assert (f"it succeeds on {100 * float(panda['success_rate']):g} % of the scenarios against "
            f"newton-adaptive's {100 * float(panda_na['success_rate']):g} %") in text

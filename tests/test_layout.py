"""The study's layout: no import circles in models/, methods/ and study/ (every import, at
module level or inside a function, counts), and index.md's assembly imports none of the
sections it assembles."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from study.index import SECTIONS, SLOTS, Committed, render_index

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("models", "methods", "study")
ALLOWED = [["methods.kernel._jit", "methods.kernel.cache"]]


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules ``name`` imports (``from A import B`` counts as A.B when that is a
    module, else as A)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in known:
                    out.add(sub)
                elif base in known:
                    out.add(base)
    out.discard(name)
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return comps


def test_no_import_circles():
    known = _modules()
    graph = {name: _imports(name, path, known) for name, path in known.items()}
    # the kernel's loader imports the compiled module on first use, which reads the loader's
    # cache settings back: a deliberate lazy import inside methods/kernel, left as it is
    assert [c for c in _cycles(graph) if c not in ALLOWED] == []


def test_the_cycle_finder_finds_one():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_index_imports_no_section():
    known = _modules()
    sections = {where.module if isinstance(where, Committed) else where.partition(":")[0]
                for _, where in SECTIONS}
    imported = _imports("study.index", known["study.index"], known)
    assert not imported & sections, imported & sections


def test_every_section_resolves_and_the_committed_slots_wait():
    from study.index import renderer

    for slot, where in SECTIONS:
        render = renderer(slot)
        if isinstance(where, Committed) and not (ROOT / where.module.replace(".", "/")).exists():
            assert render is None          # not in the tree yet: left out of the page
        else:
            assert callable(render), slot
    with pytest.raises(ValueError, match="slot"):
        renderer("nope")


def test_sections_render_in_the_declared_order(tmp_path):
    mod = tmp_path / "fake_sections.py"
    mod.write_text("def a(ctx): return '<a>'\ndef b(ctx): return None\ndef c(ctx): return '<c>'\n"
                   "def render(folder): return f'<{folder.name}>'\n")
    (tmp_path / "run").mkdir()
    import sys
    from types import SimpleNamespace

    sys.path.insert(0, str(tmp_path))
    try:
        order = (("c", "fake_sections:c"), ("b", "fake_sections:b"), ("a", "fake_sections:a"),
                 ("run", Committed("fake_sections")), ("gone", Committed("fake_sections")),
                 ("absent", Committed("no_such_module_here")))
        text = render_index(SimpleNamespace(out=tmp_path), order)  # type: ignore[arg-type]
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("fake_sections", None)
    # b said nothing, "gone" has no folder, the absent module is skipped
    assert text == "<c>\n\n<a>\n\n<run>\n"
    assert SLOTS.index("title") == 0 and SLOTS.index("suite") == 1
    assert SLOTS.index("robustness") < SLOTS.index("redundancy") < SLOTS.index("arms")


def test_every_module_imports_in_a_fresh_interpreter():
    """A module that imports one that moved (``from .store import Store`` after the store went
    to study/engine/) fails here, even when no test runs it."""
    import subprocess
    import sys

    names = sorted(n for n, p in _modules().items() if p.name != "__main__.py")
    code = ("import importlib, sys\nbad = []\nfor n in sys.argv[1:]:\n    try:\n"
            "        importlib.import_module(n)\n    except Exception as e:\n"
            "        bad.append(f'{n}: {type(e).__name__}: {e}')\nprint('\\n'.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code, *names], capture_output=True, text=True,
                         cwd=ROOT, env={**__import__("os").environ, "PYTHONPATH": str(ROOT),
                                        "MPLBACKEND": "Agg"}, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", out.stdout

"""Heavy solver libraries are imported at their first use, not by ``import methods``."""

from __future__ import annotations

import subprocess
import sys
import types

import pytest

from methods.lazy import LazyModule


def test_import_methods_leaves_the_solver_libraries_out():
    """OSQP (with scipy.sparse) and CasADi come in with the methods that use them, the tracking
    loop and the batch solve at their first read: a program that only calls ``methods.solve``
    never imports them."""
    code = ("import sys, methods; print(sorted(m for m in ('osqp', 'casadi', 'scipy.sparse', "
            "'methods.track', 'methods.batch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_the_lazy_module_reads_and_writes_the_module_itself(monkeypatch):
    name = "ikreform_lazy_probe"
    probe = types.ModuleType(name)
    probe.value = 1
    monkeypatch.setitem(sys.modules, name, probe)
    lazy = LazyModule(name)
    assert "not imported yet" in repr(lazy)
    assert lazy.value == 1 and repr(lazy).endswith("(imported)>")
    lazy.value = 2            # a write lands on the module (a test's monkeypatch works)
    assert probe.value == 2
    del lazy.value
    assert not hasattr(probe, "value")
    with pytest.raises(AttributeError):
        lazy.missing


def test_the_lazy_names_of_methods_are_their_submodules_own():
    import methods
    import methods.batch
    import methods.track

    assert methods.solve_many is methods.batch.solve_many and methods.row_seed is methods.batch.row_seed
    assert methods.BatchResult is methods.batch.BatchResult
    assert methods.track is sys.modules["methods.track"] and callable(methods.track)
    assert {"track", "solve_many"} <= set(dir(methods))
    with pytest.raises(AttributeError, match="no attribute 'nonesuch'"):
        methods.nonesuch

"""Heavy solver libraries are imported at their first use, not by ``import methods``."""

from __future__ import annotations

import subprocess
import sys
import types

import pytest

from methods.lazy import LazyModule


def test_import_methods_leaves_the_solver_libraries_out():
    """OSQP (with scipy.sparse) and CasADi come in with the methods that use them: a program
    that only calls ``methods.solve`` never imports them."""
    code = ("import sys, methods; "
            "print(sorted(m for m in ('osqp', 'casadi', 'scipy.sparse') if m in sys.modules))")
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

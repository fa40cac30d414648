"""Forward kinematics compiled for one chain: its joints' constants written into the code.

:func:`methods.kernel._jit.forward` reads the packed chain (``jf``, ``ji``, ``endT``) at every
joint and branches on the joint's kind and axis.  :func:`source` writes the same computation
for one chain as straight-line code: the branches taken once, here, and every entry of the
chain a literal (``repr`` of the float: exact).  The operations are forward's, in its order,
so the numbers are the same bit for bit (tested on every shipped arm and on chains with
prismatic, mimic and off-axis joints); without the loads and branches it takes about two
thirds of the time (10^5 configurations: panda 309 -> 185 ns a call, ur5 284 -> 179, xarm7
245 -> 168, kinova 299 -> 198).

:func:`address` compiles it once per chain and process -- a numba ``cfunc``
void(q, org, zax, R, p, rot) on data pointers -- and returns its address, which
:func:`methods.kernel._jit.run` takes as ``fk`` and calls through a pointer.  The compiled
code is cached: the source is written, once, as ``fk_<digest>.py`` in the user's cache directory
(:func:`_folder`), the digest covering the source and :mod:`._jit`'s (whose ``sincos`` it
calls), and numba caches its machine code beside it; compiling takes about 2 s, loading it from
the cache about 10 ms.  With no writable cache directory it compiles uncached.  Where it
cannot be compiled :func:`address` says so on stderr and returns 0 (as it does, silently, under
``NUMBA_DISABLE_JIT``): the kernel then uses :func:`methods.kernel._jit.forward`, the same
numbers.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import cache as kcache

_LOCK = threading.RLock()
#: a compile (or load) longer than this [s] is said on stderr: loading from the cache takes ~0.01 s
SAY_AFTER = 0.5
#: digest -> (the compiled cfunc, kept alive while its address is used; its address)
_COMPILED: dict[str, tuple[Any, int]] = {}
#: the packed chain's bytes -> its address (a batch's lookup, without writing the source again)
_ADDRESSES: dict[tuple, int] = {}


def _lit(x: float) -> str:
    """A float as an exact literal, parenthesised (a negative one may follow a minus)."""
    return f"({float(x)!r})"


def body(jf: np.ndarray, ji: np.ndarray, endT: np.ndarray) -> list[str]:
    """The statements of :func:`methods.kernel._jit.forward` for one packed chain, with q, org,
    zax, R_out and p_out arrays and ``rot`` an int: every branch that depends on the chain
    taken here, the same operations in the same order (one assignment a statement: each reads
    only values assigned before it)."""
    out: list[str] = []
    put = out.append
    k = ji.shape[0]
    for j in range(k):
        put(f"th{j} = {_lit(jf[j, 15])} * q[{int(ji[j, 1])}] + {_lit(jf[j, 16])}")
        put(f"s{j}, c{j} = _sincos(th{j})")
    for name, v in zip(("r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22"),
                       (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)):
        put(f"{name} = {v!r}")
    put("p0 = 0.0")
    put("p1 = 0.0")
    put("p2 = 0.0")
    for j in range(k):
        t = [_lit(v) for v in jf[j, 9:12]]
        for r in range(3):
            put(f"p{r} = p{r} + r{r}0 * {t[0]} + r{r}1 * {t[1]} + r{r}2 * {t[2]}")
        kind = int(ji[j, 3])
        if kind == 1:   # the placement's rotation is the identity
            for r in range(3):
                for c in range(3):
                    put(f"a{r}{c} = r{r}{c}")
        elif kind == 2:   # a signed permutation: column c is R's column s_c times +-1
            s = [int(v) for v in ji[j, 4:7]]
            b = [_lit(jf[j, 3 * s[c] + c]) for c in range(3)]
            for c in range(3):
                for r in range(3):
                    put(f"a{r}{c} = r{r}{s[c]} * {b[c]}")
        else:
            B = [[_lit(jf[j, 3 * i + c]) for c in range(3)] for i in range(3)]
            for r in range(3):
                for c in range(3):
                    put(f"a{r}{c} = r{r}0 * {B[0][c]} + r{r}1 * {B[1][c]} + r{r}2 * {B[2][c]}")
        x, y, z = (float(v) for v in jf[j, 12:15])
        X, Y, Z = _lit(x), _lit(y), _lit(z)
        if x == 0.0 and y == 0.0:
            axis = [f"a{r}2 * {Z}" for r in range(3)]
        elif x == 0.0 and z == 0.0:
            axis = [f"a{r}1 * {Y}" for r in range(3)]
        elif y == 0.0 and z == 0.0:
            axis = [f"a{r}0 * {X}" for r in range(3)]
        else:
            axis = [f"a{r}0 * {X} + a{r}1 * {Y} + a{r}2 * {Z}" for r in range(3)]
        for r in range(3):
            put(f"z{r} = {axis[r]}")
            put(f"zax[{j}, {r}] = z{r}")
        c, s_, th = f"c{j}", f"s{j}", f"th{j}"
        if int(ji[j, 0]) == 0:   # revolute: R = T exp(th [a]x)
            for r in range(3):
                put(f"org[{j}, {r}] = p{r}")
            put(f"v = 1.0 - {c}")
            if x == 0.0 and y == 0.0:
                put(f"m00 = {c}")
                put(f"m01 = -{Z} * {s_}")
                put(f"m10 = {Z} * {s_}")
                put(f"m11 = {c}")
                put(f"m22 = {c} + {Z} * {Z} * v")
                for r in range(3):
                    put(f"r{r}0 = a{r}0 * m00 + a{r}1 * m10")
                    put(f"r{r}1 = a{r}0 * m01 + a{r}1 * m11")
                    put(f"r{r}2 = a{r}2 * m22")
            elif x == 0.0 and z == 0.0:
                put(f"m00 = {c}")
                put(f"m02 = {Y} * {s_}")
                put(f"m11 = {c} + {Y} * {Y} * v")
                put(f"m20 = -{Y} * {s_}")
                put(f"m22 = {c}")
                for r in range(3):
                    put(f"r{r}0 = a{r}0 * m00 + a{r}2 * m20")
                    put(f"r{r}1 = a{r}1 * m11")
                    put(f"r{r}2 = a{r}0 * m02 + a{r}2 * m22")
            elif y == 0.0 and z == 0.0:
                put(f"m00 = {c} + {X} * {X} * v")
                put(f"m11 = {c}")
                put(f"m12 = -{X} * {s_}")
                put(f"m21 = {X} * {s_}")
                put(f"m22 = {c}")
                for r in range(3):
                    put(f"r{r}0 = a{r}0 * m00")
                    put(f"r{r}1 = a{r}1 * m11 + a{r}2 * m21")
                    put(f"r{r}2 = a{r}1 * m12 + a{r}2 * m22")
            else:
                m = {"00": f"{c} + {X} * {X} * v", "01": f"{X} * {Y} * v - {Z} * {s_}",
                     "02": f"{X} * {Z} * v + {Y} * {s_}", "10": f"{Y} * {X} * v + {Z} * {s_}",
                     "11": f"{c} + {Y} * {Y} * v", "12": f"{Y} * {Z} * v - {X} * {s_}",
                     "20": f"{Z} * {X} * v - {Y} * {s_}", "21": f"{Z} * {Y} * v + {X} * {s_}",
                     "22": f"{c} + {Z} * {Z} * v"}
                for key, expr in m.items():
                    put(f"m{key} = {expr}")
                for r in range(3):
                    for cc in range(3):
                        put(f"r{r}{cc} = a{r}0 * m0{cc} + a{r}1 * m1{cc} + a{r}2 * m2{cc}")
        else:   # prismatic: p += th z, R = T
            for r in range(3):
                put(f"p{r} = p{r} + z{r} * {th}")
                put(f"org[{j}, {r}] = p{r}")
            for r in range(3):
                for cc in range(3):
                    put(f"r{r}{cc} = a{r}{cc}")
    t = [_lit(v) for v in endT[9:12]]
    for r in range(3):
        put(f"p_out[{r}] = p{r} + r{r}0 * {t[0]} + r{r}1 * {t[1]} + r{r}2 * {t[2]}")
    put("if rot == 0:")
    put("    return")
    for c in range(3):
        b = [_lit(endT[c]), _lit(endT[3 + c]), _lit(endT[6 + c])]
        for r in range(3):
            put(f"R_out[{r}, {c}] = r{r}0 * {b[0]} + r{r}1 * {b[1]} + r{r}2 * {b[2]}")
    return out


def source(jf: np.ndarray, ji: np.ndarray, endT: np.ndarray, n: int, cache: bool) -> str:
    """The module text of the compiled forward kinematics of one packed chain with ``n`` user
    coordinates (``fk``, a numba cfunc on data pointers; ``cache``: numba's disk cache)."""
    k = ji.shape[0]
    lines = [
        '"""Forward kinematics of one chain, generated by methods.kernel.specialize (never edited)."""',
        "from numba import carray, cfunc, njit, types",
        "",
        "from methods.kernel._jit import sincos",
        "",
        "",
        f'@njit(cache={cache}, error_model="numpy")',
        "def _sincos(x):   # sincos once, called (not copied into fk seven times): a faster compile",
        "    return sincos(x)",
        "",
        "",
        "_P = types.CPointer(types.float64)",
        "",
        "",
        f'@cfunc(types.void(_P, _P, _P, _P, _P, types.int64), cache={cache}, error_model="numpy")',
        "def fk(qp, orgp, zaxp, Rp, pp, rot):",
        f"    q = carray(qp, ({n},))",
        f"    org = carray(orgp, ({k}, 3))",
        f"    zax = carray(zaxp, ({k}, 3))",
        "    R_out = carray(Rp, (3, 3))",
        "    p_out = carray(pp, (3,))",
    ]
    lines += ["    " + s for s in body(jf, ji, endT)]
    return "\n".join(lines) + "\n"


def digest(text: str) -> str:
    """The name of a generated module: the hash of its text and of :mod:`._jit`'s source (the
    ``sincos`` it calls)."""
    h = hashlib.sha1(text.encode())
    h.update(kcache.SOURCE.read_bytes())
    return h.hexdigest()[:20]


def _folder() -> Path | None:
    """Where generated modules are written, outside the package (a walker of its modules never
    meets them): ``$XDG_CACHE_HOME/ikreform/chains`` (default ``~/.cache``), else
    ``<tempdir>/ikreform-numba-<uid>/chains`` (private, as :mod:`methods.numba_cache`'s); None
    where neither is writable, or the kernel itself is not cached."""
    from ..numba_cache import _private

    kcache.prepare()
    if not kcache.CACHE:
        return None
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ikreform" / "chains"
    if kcache.writable(user):
        return user
    uid = os.getuid() if hasattr(os, "getuid") else 0
    root = Path(tempfile.gettempdir()) / f"ikreform-numba-{uid}"
    if _private(root) and kcache.writable(root / "chains"):
        return root / "chains"
    return None


def _write_once(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` unless it is there already (atomically: another process may
    write the same file; a rewrite would renew its time stamp and numba's cache with it)."""
    try:
        if path.read_text() == text:
            return
    except OSError:
        pass
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _compile(text: str, name: str, uncached: str) -> tuple[Any, Path | None]:
    """(the cfunc ``fk`` of the module text ``text``, the folder it is cached in): imported
    from ``<name>.py`` in :func:`_folder` (numba caches it beside it), or, without a writable
    directory, compiled from ``uncached`` (the same module without numba's cache; folder None)."""
    from ..numba_cache import prepare as prepare_source

    folder = _folder()
    if folder is None:
        namespace: dict[str, Any] = {}
        exec(compile(uncached, f"<ikreform {name}>", "exec"), namespace)
        return namespace["fk"], None
    path = folder / f"{name}.py"
    _write_once(path, text)
    prepare_source(path)   # numba's cache of it beside it (or where the kernel's rules say)
    module_name = f"_ikreform_{name}"   # in sys.modules: numba's cache finds the module by name
    module = sys.modules.get(module_name)
    if module is None:
        spec = importlib.util.spec_from_file_location(module_name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[module_name]
            raise
    return module.fk, folder


def address(jf: np.ndarray, ji: np.ndarray, endT: np.ndarray, n: int, label: str = "the arm") -> int:
    """The address of the forward kinematics compiled for this packed chain (n user
    coordinates), for :func:`methods.kernel._jit.run`'s ``fk``: compiled, or loaded from the
    cache, once per chain and process (thread-safe).  0 where it cannot be (said on stderr
    once): the kernel then uses :func:`methods.kernel._jit.forward`, the same numbers."""
    from numba.core import config

    if config.DISABLE_JIT:
        return 0
    key = (jf.tobytes(), ji.tobytes(), endT.tobytes(), jf.shape, ji.shape, n)
    known = _ADDRESSES.get(key)
    if known is not None:
        return known
    text = source(jf, ji, endT, n, cache=True)
    name = "fk_" + digest(text)
    hit = _COMPILED.get(name)
    if hit is not None:
        _ADDRESSES[key] = hit[1]
        return hit[1]
    with _LOCK:
        hit = _COMPILED.get(name)
        if hit is None:
            kcache.load()   # the kernel first (its cache directory, its sincos)
            t0 = time.perf_counter()
            try:
                f, folder = _compile(text, name, source(jf, ji, endT, n, cache=False))
                hit = (f, int(f.address))
                took = time.perf_counter() - t0
                if took > SAY_AFTER:   # compiled, not loaded from the cache
                    where = f"cached in {folder}" if folder is not None else "not cached"
                    print(f"ikreform: forward kinematics compiled for {label} in {took:.1f} s "
                          f"(once; {where})", file=sys.stderr, flush=True)
            except Exception as exc:   # a kernel that still runs beats a batch that fails
                print(f"ikreform: the forward kinematics of {label} could not be compiled for it "
                      f"({type(exc).__name__}: {exc}); the generic one is used (the same numbers)",
                      file=sys.stderr, flush=True)
                hit = (None, 0)
            _COMPILED[name] = hit
        _ADDRESSES[key] = hit[1]
    return hit[1]

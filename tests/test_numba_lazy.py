"""A kernel loaded from the cache keeps its linking bitcode unparsed until something needs it
(``iclsafe/_numba_lazy.py``), and everything Numba does with it works as before: calls from Python, a kernel compiled
later that calls it, the engine's answer about a name inside it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# In a fresh interpreter with the given cache: call iclsafe's mm and mv (compiled the first time, loaded after) and
# note whether their libraries' bitcode is still unparsed; compile a kernel of the user's own that calls mm (it links
# mm's library; Numba's compile also asks the engine about names it has not defined, which reads every unparsed
# library); then load dot and ask the engine about a name defined only inside dot's bitcode.
_CHILD = """
import json
import numpy as np
from llvmlite import binding as ll
from numba import njit
from numba.core.registry import cpu_target
from iclsafe._linalg import dot, mm, mv
A, B, x = np.arange(6.0).reshape(2, 3), np.arange(12.0).reshape(3, 4) - 5.0, np.array([1.0, -2.0, 0.5])
out = {"product": float(np.max(np.abs(mm(A, B) - A @ B))), "mv": float(np.max(np.abs(mv(A, x) - A @ x)))}
mm_library = mm.overloads[mm.signatures[0]].library
mv_library = mv.overloads[mv.signatures[0]].library
key = "_iclsafe_linking_bitcode"
out["unparsed"] = [key in mm_library.__dict__, key in mv_library.__dict__]
@njit(cache=False)
def twice(a, b):
    return 2.0 * mm(a, b)
out["caller"] = float(np.max(np.abs(twice(A, B) - 2.0 * (A @ B))))
out["unparsed_after_caller"] = [key in mm_library.__dict__, key in mv_library.__dict__]
engine = cpu_target.target_context.codegen()._engine
out["dot"] = float(abs(dot(x, x) - x @ x))
dot_library = dot.overloads[dot.signatures[0]].library
out["dot_unparsed"] = key in dot_library.__dict__
if key in dot_library.__dict__:
    module = ll.parse_bitcode(dot_library.__dict__[key])
    inner = sorted(g.name for gs in (module.functions, module.global_variables) for g in gs if not g.is_declaration)
    hidden = [name for name in inner if name not in engine._defined_symbols]
    out["hidden_before"] = len(hidden)
    out["asked"] = engine.is_symbol_defined(hidden[0]) if hidden else None
    out["parsed_by_asking"] = key not in dot_library.__dict__
    out["hidden_after"] = sum(name not in engine._defined_symbols for name in inner)
out["unknown"] = engine.is_symbol_defined("no_such_symbol_anywhere")
print(json.dumps(out))
"""


def _run(cache: Path) -> dict[str, object]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"), reason="needs the compiler")
def test_a_kernel_loaded_from_the_cache_parses_its_bitcode_only_when_asked(tmp_path: Path) -> None:
    compiled = _run(tmp_path)  # compiled here (and cached): Numba's own path, nothing left unparsed
    assert compiled["product"] == 0.0 and compiled["mv"] == 0.0 and compiled["caller"] == 0.0 and compiled["dot"] == 0.0
    assert compiled["unparsed"] == [False, False] and compiled["dot_unparsed"] is False and compiled["unknown"] is False

    loaded = _run(tmp_path)  # loaded from the cache
    assert loaded["product"] == 0.0 and loaded["mv"] == 0.0
    assert loaded["unparsed"] == [True, True]
    assert loaded["caller"] == 0.0  # a kernel compiled later links mm's unparsed library and calls it
    assert loaded["unparsed_after_caller"] == [False, False]
    assert loaded["dot"] == 0.0 and loaded["dot_unparsed"] is True
    assert isinstance(loaded["hidden_before"], int) and loaded["hidden_before"] > 0  # names Numba's load would note
    assert loaded["asked"] is True and loaded["parsed_by_asking"] is True and loaded["hidden_after"] == 0
    assert loaded["unknown"] is False

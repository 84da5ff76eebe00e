"""iclsafe's cached kernels loaded without reading their linking copy until something links against them.

Numba caches a compiled kernel as its machine code plus a second copy of the same code as LLVM bitcode, the "module
for linking" that a kernel compiled later inlines when it calls this one. Loading a kernel from the cache parses
that bitcode and walks every function and global in it to note their names (``JitEngine._defined_symbols``): for the
compiled chunk of the point mass, 1.8 MB of bitcode and some 1750 names, 0.1-0.4 s of a warm start (which only
calls the kernels; it compiles nothing against them).

While one of iclsafe's kernels is rebuilt from its cache (:func:`loading`, used by ``iclsafe._jit``), its library
keeps the bitcode unparsed and notes only the function's own three names (:class:`numba.core.funcdesc.FunctionDescriptor`):
its symbol, its CPython wrapper (what a call from Python resolves) and its C wrapper (first-class and ``cfunc``
use). The bitcode is parsed, and its names noted, the first time anything asks for the library's module for linking
(a kernel compiled later that calls it), or when the engine is asked about a name it does not know (every library
still unparsed is read then, so the engine answers as after Numba's own load; two differences: a library freed
before it was read has its names forgotten, and a kernel without a C wrapper, which iclsafe has not, is said to
have one). Numba's compiler asks about such names whenever it compiles an overload, so a process that compiles
anything reads them all then; a warm run compiles nothing. Parsing holds Numba's compiler lock. Code that is not iclsafe's, and a kernel compiled in this process,
are loaded by Numba's own code unchanged.

:func:`install` patches three Numba internals (``CPUCodeLibrary._unserialize`` and ``_get_module_for_linking``,
``JitEngine.is_symbol_defined``), written against Numba 0.61-0.69 (the versions iclsafe allows; the three and the
cache's rebuild are the same code from 0.61 to 0.68); it does nothing when they are not there, and a load whose
first steps fail on another layout goes to Numba's own code.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_BITCODE = "_iclsafe_linking_bitcode"  # the library attribute that holds the unparsed bitcode
_entry_names: tuple[str, ...] | None = None  # set while one of iclsafe's kernels is rebuilt (Numba's compile lock held)
_unparsed: list[weakref.ref[Any]] = []  # libraries loaded with their bitcode unparsed


@contextmanager
def loading(fndesc: Any) -> Iterator[None]:
    """While in the block, a library rebuilt from the cache for the function ``fndesc`` (a
    :class:`~numba.core.funcdesc.FunctionDescriptor`) keeps its linking bitcode unparsed."""
    global _entry_names
    names = (fndesc.mangled_name, fndesc.llvm_cpython_wrapper_name, fndesc.llvm_cfunc_wrapper_name)
    saved, _entry_names = _entry_names, names
    try:
        yield
    finally:
        _entry_names = saved


def parse_all() -> int:
    """Parse every library still unparsed and note its names (what Numba's own load does at once); the count."""
    from numba.core.compiler_lock import global_compiler_lock

    done = 0
    with global_compiler_lock:
        while _unparsed:
            library = _unparsed.pop()()
            if library is not None and _BITCODE in library.__dict__:
                library._get_module_for_linking()
                done += 1
    return done


_numba: dict[str, Any] = {}  # Numba's own functions that install() replaced, by name


def _unserialize(cls: Any, codegen: Any, state: Any) -> Any:
    """``CPUCodeLibrary._unserialize``: Numba's, but for one of iclsafe's kernels the bitcode stays unparsed."""
    names = _entry_names
    if names is None or len(state) != 3 or state[1] != "object":
        return _numba["_unserialize"](cls, codegen, state)
    try:
        name, _, (object_code, linking_bitcode) = state
        library = codegen.create_library(name)
        library.enable_object_caching()
        library._set_compiled_object(object_code)
        symbols = codegen._engine._defined_symbols
    except (AttributeError, TypeError, ValueError):  # another layout: nothing is in the engine yet
        return _numba["_unserialize"](cls, codegen, state)
    library.__dict__[_BITCODE] = linking_bitcode
    library._finalize_final_module()
    symbols.update(names)
    _unparsed.append(weakref.ref(library))
    return library


def _get_module_for_linking(self: Any) -> Any:
    """``CPUCodeLibrary._get_module_for_linking``: parses the unparsed bitcode first (under the compiler lock, so
    another thread sees the bitcode or the parsed module, never neither)."""
    if _BITCODE in self.__dict__:
        from llvmlite import binding as ll
        from numba.core.compiler_lock import global_compiler_lock

        with global_compiler_lock:
            bitcode = self.__dict__.get(_BITCODE)
            if bitcode is not None:
                module = ll.parse_bitcode(bitcode)
                self._codegen._engine._load_defined_symbols(module)
                self._shared_module = module
                del self.__dict__[_BITCODE]
    return _numba["_get_module_for_linking"](self)


def _is_symbol_defined(self: Any, name: str) -> bool:
    """``JitEngine.is_symbol_defined``: a name not noted yet is looked for in every unparsed library."""
    if name in self._defined_symbols:
        return True
    return parse_all() > 0 and name in self._defined_symbols


def install() -> bool:
    """Patch Numba's loading as the module docstring says (once); ``False`` if its internals are not as expected."""
    if _numba:
        return True
    try:
        from numba.core.codegen import CPUCodeLibrary, JitEngine
    except ImportError:
        return False
    unserialize = CPUCodeLibrary.__dict__.get("_unserialize")
    for_linking = CPUCodeLibrary.__dict__.get("_get_module_for_linking")
    defined = JitEngine.__dict__.get("is_symbol_defined")
    if not (isinstance(unserialize, classmethod) and callable(for_linking) and callable(defined)):
        return False
    _numba.update(_unserialize=unserialize.__func__, _get_module_for_linking=for_linking, is_symbol_defined=defined)
    CPUCodeLibrary._unserialize = classmethod(_unserialize)  # type: ignore[method-assign,assignment]
    CPUCodeLibrary._get_module_for_linking = _get_module_for_linking  # type: ignore[method-assign]
    JitEngine.is_symbol_defined = _is_symbol_defined  # type: ignore[method-assign]
    return True

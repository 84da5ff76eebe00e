"""iclsafe's cached kernels loaded without reading their linking copy until something links against them.

Numba caches a compiled kernel as its machine code plus a second copy of the same code as LLVM bitcode, the "module
for linking" that a kernel compiled later inlines when it calls this one. Loading a kernel from the cache parses
that bitcode and walks every function and global in it to note their names (``JitEngine._defined_symbols``): for the
compiled chunk of the point mass, 1.8 MB of bitcode and some 1700 names, a tenth of a second; about a quarter of a
warm start's 1.4 s in all, though a warm start only calls the kernels, it compiles nothing against them.

While one of iclsafe's kernels is rebuilt from its cache (:func:`loading`, used by ``iclsafe._jit``), its library
keeps the bitcode unparsed and notes only the names a call from Python resolves: the function and its two
wrappers (:class:`numba.core.funcdesc.FunctionDescriptor`). The bitcode is parsed, and its names noted, the first
time anything asks for the library's module for linking (a kernel compiled later that calls it), or when the engine
is asked about a name it does not know (every library still unparsed is read then, so the answer is the one Numba
would give without this module). Code that is not iclsafe's, and a kernel compiled in this process, are loaded by
Numba's own code unchanged.

:func:`install` patches three Numba internals (``CPUCodeLibrary._unserialize`` and ``_get_module_for_linking``,
``JitEngine.is_symbol_defined``), written against Numba 0.61-0.69 (the versions iclsafe allows); it does nothing
when they are not as expected.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_BITCODE = "_iclsafe_linking_bitcode"  # the library attribute that holds the unparsed bitcode
_entry_names: tuple[str, ...] | None = None  # set while one of iclsafe's kernels is rebuilt (under Numba's compile lock)
_unparsed: list[weakref.ref[Any]] = []  # libraries loaded with their bitcode unparsed
_installed = False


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
    done = 0
    while _unparsed:
        library = _unparsed.pop()()
        if library is not None and getattr(library, _BITCODE, None) is not None:
            library._get_module_for_linking()
            done += 1
    return done


def install() -> bool:
    """Patch Numba's loading as the module docstring says (once); ``False`` if its internals are not as expected."""
    global _installed
    if _installed:
        return True
    try:
        from llvmlite import binding as ll
        from numba.core.codegen import CPUCodeLibrary, JitEngine
    except ImportError:
        return False
    unserialize = CPUCodeLibrary.__dict__.get("_unserialize")
    for_linking = CPUCodeLibrary.__dict__.get("_get_module_for_linking")
    defined = JitEngine.__dict__.get("is_symbol_defined")
    if not (isinstance(unserialize, classmethod) and callable(for_linking) and callable(defined)):
        return False
    numba_unserialize = unserialize.__func__

    def _unserialize(cls: Any, codegen: Any, state: Any) -> Any:
        names = _entry_names
        if names is None or len(state) != 3 or state[1] != "object":
            return numba_unserialize(cls, codegen, state)
        name, _, (object_code, linking_bitcode) = state
        library = codegen.create_library(name)
        library.enable_object_caching()
        library._set_compiled_object(object_code)
        setattr(library, _BITCODE, linking_bitcode)
        library._finalize_final_module()
        codegen._engine._defined_symbols.update(names)
        _unparsed.append(weakref.ref(library))
        return library

    def _get_module_for_linking(self: Any) -> Any:
        bitcode = self.__dict__.pop(_BITCODE, None)
        if bitcode is not None:
            self._shared_module = ll.parse_bitcode(bitcode)
            self._codegen._engine._load_defined_symbols(self._shared_module)
        return for_linking(self)

    def is_symbol_defined(self: Any, name: str) -> bool:
        if name in self._defined_symbols:
            return True
        return parse_all() > 0 and name in self._defined_symbols

    CPUCodeLibrary._unserialize = classmethod(_unserialize)  # type: ignore[method-assign,assignment]
    CPUCodeLibrary._get_module_for_linking = _get_module_for_linking  # type: ignore[method-assign]
    JitEngine.is_symbol_defined = is_symbol_defined  # type: ignore[method-assign]
    _installed = True
    return True

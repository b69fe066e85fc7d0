"""Numba's on-disk cache for a module whose kernels call kernels of other files.

Numba keys a cached kernel to its own source file only, so a kernel that calls one in another
file keeps running the callee's old compiled code after that file changes (numba/numba#8396).
:func:`cache_with` gives one module's kernels a cache stamp over its own file and the files of
its callees, so a change in any of them compiles the module's kernels afresh. It uses Numba's
cache locators (an internal interface, stable for years); where they are not as expected it
returns False and the module compiles its kernels at each start instead of caching them.
"""

from __future__ import annotations

import os
from typing import Any


def cache_with(module_file: str, *callee_files: str) -> bool:
    """Register a cache stamp for the kernels defined in ``module_file`` that covers
    ``callee_files`` too; returns whether ``@njit(cache=True)`` is safe for them."""
    try:
        from numba.core import caching

        # the names since Numba 0.59; before, each with a leading underscore
        def named(name: str) -> Any:
            return getattr(caching, name, None) or getattr(caching, "_" + name)

        bases = [named("UserProvidedCacheLocator"), named("InTreeCacheLocator"),
                 named("UserWideCacheLocator")]
        locators = named("CacheImpl")._locator_classes
        digest = caching._hash_source_file
    except (ImportError, AttributeError):
        return False
    target = os.path.realpath(module_file)
    files = (target, *(os.path.realpath(f) for f in callee_files))

    class _Covering:
        def get_source_stamp(self) -> Any:
            out = []
            for path in files:
                st = os.stat(path)
                out.append(digest(path, st.st_mtime, st.st_size))
            return tuple(out)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if os.path.realpath(py_file) != target:
                return None
            return super().from_function(py_func, py_file)

    locators[:0] = [type(f"Covering{b.__name__}", (_Covering, b), {}) for b in bases]
    return True

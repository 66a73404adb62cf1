"""The kernels' compiler: numba, imported only when a kernel needs it, and the ahead-of-time build.

``@njit(**options)`` takes :func:`numba.njit`'s options and returns a :class:`Kernel`. A call
goes to the kernel's ahead-of-time build (:mod:`tplat_sensing.aot`, a bootstrap step) when the
build exists, matches the sources and this CPU, and takes the arguments. Otherwise it goes to the
numba dispatcher, made on first need with the same options (and numba's on-disk cache).

Why: importing numba costs 0.35 s here, and loading its registries for the first kernel another
0.3 s, most of a 300 s replay's start-up (design notes sec. 15, "Start-up without numba"). A
replay or a sensing node whose kernels are all in the build never imports numba.

When the first dispatcher is made, every kernel gets its dispatcher at once, and the globals of
the package's modules are rebound from :class:`Kernel` to the dispatchers, so numba compiles calls
between kernels as it always did (:func:`materialize`). From then on the process runs on numba
(the same results, to rounding: ``tests/test_aot.py``). Set ``TPLAT_NO_AOT=1`` to run on numba alone (the tests of the
jitted path, debugging).
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["Kernel", "njit", "materialize", "register_namespace", "kernel", "numba_loaded"]

_KERNELS: dict[str, Kernel] = {}
_NAMESPACES: list[Any] = []
_UNRESOLVED = object()
_LOCK = threading.RLock()
_state: dict[str, Any] = {"numba": None, "aot": _UNRESOLVED}


def numba_loaded() -> bool:
    """Whether this process has made the numba dispatchers (imported numba for a kernel)."""
    return _state["numba"] is not None


def _aot_functions() -> Any:
    """The ahead-of-time build's module if it is usable here, else None (resolved once)."""
    if _state["aot"] is _UNRESOLVED:
        _state["aot"] = None
        if not os.environ.get("TPLAT_NO_AOT") and not os.environ.get("TPLAT_NO_JIT"):
            from tplat_sensing import aot

            _state["aot"] = aot.load()
    return _state["aot"]


def _never(args: tuple) -> bool:
    return False


class Kernel:
    """A compiled function: its ahead-of-time build where usable, else numba's dispatcher (made on first need)."""

    def __init__(self, fn: Callable, options: dict[str, Any]) -> None:
        self.py_func = fn
        self.options = options
        self.key = f"{fn.__module__}.{fn.__name__}"
        self.__name__, self.__qualname__, self.__doc__ = fn.__name__, fn.__qualname__, fn.__doc__
        self.__module__ = fn.__module__
        self._dispatcher: Any = None
        self._aot: Any = _UNRESOLVED
        self._fits: Callable[[tuple], bool] = _never

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        aot = self._aot if self._aot is not _UNRESOLVED else self.aot
        # the build's unboxing trusts its signature (a wrong dtype is read as garbage), so the types are checked
        if aot is not None and not kwargs and self._fits(args):
            return aot(*args)
        return self.dispatcher(*args, **kwargs)

    @property
    def aot(self) -> Any:
        """The ahead-of-time function, or None (no build, stale, or not exported)."""
        if self._aot is _UNRESOLVED:
            mod = _aot_functions()
            fn = None if mod is None else getattr(mod, export_name(self.key), None)
            if fn is not None:
                from tplat_sensing import aot

                self._fits = aot.argument_check(self.key)
            self._aot = fn
        return self._aot

    @property
    def dispatcher(self) -> Any:
        """numba's dispatcher of this kernel (all kernels' are made on the first need)."""
        if _state["numba"] is None:  # set once every dispatcher is made and every global rebound
            materialize()
        return self._dispatcher

    def __getattr__(self, name: str) -> Any:  # signatures, inspect_llvm, ...: the dispatcher's
        if name.startswith("__") or name in ("_dispatcher", "_aot", "_fits", "py_func", "options", "key"):
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __reduce__(self) -> tuple:
        return kernel, (self.key,)

    def __repr__(self) -> str:
        return f"<Kernel {self.key}>"


def kernel(key: str) -> Kernel:
    """The kernel of this ``module.name`` (its module must be imported)."""
    if key not in _KERNELS:
        import importlib

        importlib.import_module(key.rsplit(".", 1)[0])
    return _KERNELS[key]


def export_name(key: str) -> str:
    """The ahead-of-time build's name of kernel ``key``."""
    return key.replace(".", "__")


def njit(**options: Any) -> Callable[[Callable], Any]:
    """``numba.njit(**options)``, compiled when first needed; a :class:`Kernel` (a dispatcher once numba is loaded)."""

    def wrap(fn: Callable) -> Any:
        k = Kernel(fn, options)
        if k.key in _KERNELS and _KERNELS[k.key].py_func is not fn:
            raise ValueError(f"two kernels named {k.key}")
        _KERNELS[k.key] = k
        with _LOCK:
            if _state["numba"] is not None:  # numba already loaded: the dispatcher itself (registered for kernel())
                k._dispatcher = _state["numba"].njit(**options)(fn)
                return k._dispatcher
        return k

    return wrap


def register_namespace(ns: Any) -> Any:
    """An object whose attributes are kernels (``models.kernels.kernels``): rebound to the dispatchers with the rest."""
    _NAMESPACES.append(ns)
    return ns


def _rebind(d: dict[str, Any]) -> None:
    for name, v in list(d.items()):
        if isinstance(v, Kernel):
            d[name] = v._dispatcher


def materialize() -> None:
    """Import numba, make every kernel's dispatcher, and rebind the globals kernels' code reads to them."""
    with _LOCK:  # a node's callbacks may need their first kernel on two threads at once
        if _state["numba"] is not None:
            return
        import numba

        for k in _KERNELS.values():
            if k._dispatcher is None:
                k._dispatcher = numba.njit(**k.options)(k.py_func)
        _rebind_all()
        _state["numba"] = numba


def _rebind_all() -> None:
    spaces = {id(k.py_func.__globals__): k.py_func.__globals__ for k in _KERNELS.values()}
    for name, mod in list(sys.modules.items()):
        if mod is not None and name.partition(".")[0] in ("tplat_sensing", "tplat_sim"):
            spaces.setdefault(id(vars(mod)), vars(mod))
    for d in spaces.values():
        _rebind(d)
    for ns in _NAMESPACES:
        _rebind(vars(ns))

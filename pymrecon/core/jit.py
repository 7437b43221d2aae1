"""The kernels compiled by Numba, or run as the Python they are: one choice a process.

The numeric kernels (pymrecon.core.kernel, the tyre models' ``body_forces``, zones, the
tracks' accumulators, the engine's gather and scatter) are written as plain Python over
arrays and decorated with :func:`njit`:

- **compiled** (the default): ``numba.njit``, cached on disk. Fast a step, but a process
  pays about a second for Numba's import and for loading its cache at the first call.
- **interpreted**: the functions themselves, Numba never imported. The same operations
  in the same order on the same IEEE doubles: Numba calls the C library's ``cos``,
  ``sin``, ``exp`` and ``hypot`` as numpy's scalar functions do, and no fastmath lets it
  reorder anything, so the results are the same to the bit
  (tests/test_kernels_interpreted.py holds every bundled scenario to it). A step costs
  several times as much, so this pays for one short simulation alone
  (``pymrecon simulate``), not for a search.

The choice is made once a process, when the first kernel module is imported: by
:func:`interpret` before that, or by the environment variable ``PYMRECON_KERNELS``
(``compiled`` or ``interpreted``), which wins. A caller that must read its input first (to
know how much it will simulate) calls :func:`defer`: the kernel modules imported meanwhile
keep their functions as Python (any call of them runs interpreted) until :func:`mode` is
first asked, and are compiled then if that is the choice.

Interpreted, a record array a kernel reads is handed to it as :func:`records` (a list of
plain objects, quick to read), and one it writes as :func:`writable_records` (a
``numpy.recarray`` view, whose records write through).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from pymrecon.errors import InputError

F = TypeVar("F", bound=Callable[..., Any])

#: The environment variable that chooses (its values: :data:`MODES`).
VARIABLE = "PYMRECON_KERNELS"
MODES = ("compiled", "interpreted")

_wanted = "compiled"  #: what :func:`interpret` asked for
_mode: str | None = None  #: the mode in force, once chosen
_deferred = False  #: :func:`defer` was called and the mode is not chosen yet
#: functions decorated while deferred: (function, Numba's options)
_pending: list[tuple[Callable[..., Any], dict[str, Any]]] = []
#: what to do once the kernels are compiled (while not chosen yet)
_when_compiled: list[Callable[[], None]] = []
_compiled: dict[Callable[..., Any], Any] = {}  #: a deferred function's dispatcher


def interpret() -> bool:
    """Ask for interpreted kernels in this process (unless ``PYMRECON_KERNELS`` says
    otherwise). Returns whether they will be interpreted: not if the mode was already
    chosen compiled (the kernels then stay compiled; the results are the same)."""
    global _wanted
    if _mode is None:
        _wanted = "interpreted"
    return mode() == "interpreted"


def defer() -> None:
    """Leave the choice open until :func:`mode` is first asked: the kernel modules
    imported until then keep their functions as Python."""
    global _deferred
    if _mode is None:
        _deferred = True


def mode() -> str:
    """The mode of this process's kernels ("compiled" or "interpreted"), chosen by this
    first call (or the first kernel module's import, unless deferred)."""
    global _mode
    if _mode is None:
        chosen = os.environ.get(VARIABLE, "").strip().lower() or _wanted
        if chosen not in MODES:
            raise InputError(VARIABLE, f"{os.environ[VARIABLE]!r} is not one of {', '.join(MODES)}")
        _mode = chosen
        if chosen == "compiled":
            _compile_pending()
    return _mode


def compiled() -> bool:
    """Whether this process's kernels are compiled by Numba."""
    return mode() == "compiled"


def njit(**options: Any) -> Callable[[F], F]:
    """``numba.njit(**options)`` when compiled; interpreted, the function as it is."""

    def decorate(function: F) -> F:
        if _mode is None and _deferred:
            _pending.append((function, options))
            return function
        if compiled():
            from numba import njit as numba_njit

            return numba_njit(**options)(function)  # type: ignore[no-any-return]
        return function

    return decorate


def when_compiled(action: Callable[[], None]) -> None:
    """Run ``action`` once the kernels are compiled: now if they are, when they are chosen
    so if that is still open, never if they are interpreted."""
    if _mode is None and _deferred:
        _when_compiled.append(action)
    elif compiled():
        action()


def current(function: Callable[..., Any]) -> Any:
    """What a kernel function is now: its Numba dispatcher where it was compiled after a
    deferred choice, else itself."""
    return _compiled.get(function, function)


def _compile_pending() -> None:
    """The functions decorated while deferred, compiled and put in their modules' place
    (callers look them up there, as compiled code does when Numba compiles it)."""
    from numba import njit as numba_njit

    for function, options in _pending:
        dispatcher = numba_njit(**options)(function)
        _compiled[function] = dispatcher
        setattr(sys.modules[function.__module__], function.__name__, dispatcher)
    _pending.clear()
    for action in _when_compiled:
        action()
    _when_compiled.clear()


class _Record:
    """One record of a record array as the interpreted kernels read it: its fields as
    attributes (a scalar as a float, a vector as a tuple of floats, anything larger as an
    array), and its array's ``dtype``."""

    dtype: np.dtype[Any]


def records(array: NDArray[Any]) -> Any:
    """A record array (N,) as a kernel reads it: the array itself when compiled;
    interpreted, a list of N records (reads only: nothing written to one reaches the
    array)."""
    if compiled():
        return array
    names = array.dtype.names or ()
    out = []
    for row in array:
        record = _Record()
        record.dtype = array.dtype
        for name in names:
            value = row[name]
            if value.ndim == 0:
                value = float(value)
            elif value.ndim == 1:
                value = tuple(value.tolist())
            else:
                value = np.array(value)
            setattr(record, name, value)
        out.append(record)
    return out


def writable_records(array: NDArray[Any]) -> NDArray[Any]:
    """A record array a kernel writes (its fields by attribute): the array itself when
    compiled; interpreted, its ``numpy.recarray`` view (the same memory)."""
    return array if compiled() else array.view(np.recarray)

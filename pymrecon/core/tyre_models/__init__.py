"""Tyre models: what the tyres of a sliding vehicle do to it, one module a model.

A model is a :class:`TyreModel`, registered by the module that defines it
(:mod:`pymrecon.core.tyre_models.locked`, four locked wheels, is the first). It states:

- ``fields``: its per-body constants, ``(name, shape)`` pairs of float64. A body's constants
  are one record: the chassis fields every body has (:data:`pymrecon.core.kernel.CHASSIS_FIELDS`:
  the rest test, the aerodynamic damping, the outline, the wheel positions, the road's
  friction) followed by its model's fields.
  :func:`pymrecon.core.kernel.constants_dtype` composes that record, the one declaration
  of the layout; nothing else spells out a column.
- ``constants(bodies, mu, g_mps2, dt)``: those fields for each body (anything with
  ``mass_kg``, ``yaw_inertia_kgm2``, ``wheels_local()`` and ``wheels``, a
  pymrecon.model.wheels.Wheels or None), ``{name: (V, *shape)}``, and the chassis' rest
  thresholds ``speed_threshold`` and ``yaw_threshold`` on a road of friction ``mu``.
- ``reference(k, t, grip, angle, velocity, yaw_rate)``: the readable numpy statement, for
  N bodies with records ``k`` (N,), ``t`` s after the impact, each wheel's ``grip`` (N, 4)
  (its friction over the road's: 1 but in a friction zone), heading ``angle`` (N,) rad,
  ``velocity`` (N, 2) m/s and ``yaw_rate`` (N,) rad/s in the global frame: the tyres'
  force (N, 2) N (global) and yaw torque (N,) N m.
- ``body_forces(k, t, grip, u, v, omega, fu, fv, torque)``: the same for one body, compiled
  (``@njit(cache=True, nogil=True)``, plain IEEE arithmetic): its record ``k``, the time,
  its wheels' ``grip`` (4,), its velocity in body axes ``u, v`` (m/s) and ``omega``
  (rad/s); adds the tyres' force (body axes) and torque to ``fu, fv, torque`` and returns
  them. The kernel calls it once a body a step, through :func:`tyre_forces`; tests hold
  it to ``reference``.

A second model is a new module of this package that builds and registers its TyreModel
(:mod:`pymrecon.core.tyre_models.wheels`, rolling, braked, locked and steered wheels, is
one); the kernel, the layout and the engine stay as they are.

How the kernel finds the model: :func:`tyre_forces` is resolved by Numba when it compiles,
from the record type of ``k``, so each model's kernel is compiled (and cached) for that
model alone, its tyre code inlined. The first field of a model carries, as its title, the
model's name and a digest of its module's source: Numba's on-disk cache only watches the
file of the function it caches, and the digest in the type makes an edited model a new
type, so nothing compiled for the old source is loaded again.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from pymrecon.core import jit

Array = NDArray[np.float64]
#: (name, shape) of a float64 field of a body's constants record; shape () for a scalar.
Field = tuple[str, tuple[int, ...]]


class VehicleLike(Protocol):
    """What a tyre model reads of a body: its vehicle's mass, inertia and wheels
    (pymrecon.model.vehicle.Vehicle has them) and its wheels' states (``wheels``: a
    pymrecon.model.wheels.Wheels, or None for four locked wheels)."""

    @property
    def mass_kg(self) -> float: ...

    @property
    def yaw_inertia_kgm2(self) -> float: ...

    def wheels_local(self) -> Array: ...

    @property
    def wheels(self) -> Any: ...


def source_digest(*files: str | Path) -> str:
    """A short digest (hex) of these source files' contents ("unread" for any not there)."""
    h = hashlib.sha256()
    for f in files:
        try:
            h.update(Path(f).read_bytes())
        except OSError:
            h.update(b"unread")
    return h.hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class TyreModel:
    """One tyre model (see the module's docstring for what each member does)."""

    name: str
    fields: tuple[Field, ...]
    constants: Callable[[Sequence[VehicleLike], float, float, float], dict[str, Array]]
    reference: Callable[[NDArray[Any], float, Array, Array, Array, Array], tuple[Array, Array]]
    body_forces: Any  #: a Numba dispatcher
    source: str  #: the file defining the model (its digest goes into the record type)

    @cached_property
    def title(self) -> str:
        """The title of the model's first field, which names it in the record type."""
        return f"tyre model {self.name}, source {source_digest(self.source)}"


_MODELS: dict[str, TyreModel] = {}  #: by title


def register(model: TyreModel) -> TyreModel:
    """Make ``model`` known to the kernel (by its title); returns it."""
    if not model.fields:
        raise ValueError(f"tyre model {model.name!r} has no constants fields")
    known = _MODELS.get(model.title)
    if known is not None and known is not model:
        raise ValueError(f"a tyre model named {model.name!r} is already registered")
    _MODELS[model.title] = model
    return model


def model_of(dtype: np.dtype[Any]) -> TyreModel:
    """The registered model of a body constants record dtype."""
    model = _BY_DTYPE.get(dtype)
    if model is not None:
        return model
    for name in dtype.names or ():
        title = dtype.fields[name][2] if len(dtype.fields[name]) > 2 else None  # type: ignore[index]
        if title in _MODELS:
            _BY_DTYPE[dtype] = _MODELS[title]
            return _MODELS[title]
    raise LookupError(f"no registered tyre model in the record {dtype}")


_BY_DTYPE: dict[np.dtype[Any], TyreModel] = {}  #: model_of's answers


def tyre_forces(
    k: Any,
    t: float,
    grip: Array,
    u: float,
    v: float,
    omega: float,
    fu: float,
    fv: float,
    torque: float,
) -> tuple[float, float, float]:
    """The tyre forces of one body by its model (``body_forces`` of the model whose record
    ``k`` is). In compiled code Numba resolves the model when it compiles; interpreted
    (pymrecon.core.jit), it is looked up by the record's dtype."""
    model = model_of(k.dtype)
    return model.body_forces(k, t, grip, u, v, omega, fu, fv, torque)  # type: ignore[no-any-return]


def _register_overload() -> None:
    """Teach Numba :func:`tyre_forces` (compiled kernels only: Numba is not imported
    otherwise)."""
    from numba import types
    from numba.extending import overload

    @overload(tyre_forces, jit_options={"nogil": True})
    def _tyre_forces(k, t, grip, u, v, omega, fu, fv, torque):  # type: ignore[no-untyped-def]
        if not isinstance(k, types.Record):
            return None
        titles = {field.title for field in k.fields.values()}
        models = [m for title, m in _MODELS.items() if title in titles]
        if len(models) != 1:
            raise TypeError(f"no registered tyre model in the record {k}")
        body_forces = jit.current(models[0].body_forces)  # compiled after a deferred choice

        def impl(k, t, grip, u, v, omega, fu, fv, torque):  # type: ignore[no-untyped-def]
            return body_forces(k, t, grip, u, v, omega, fu, fv, torque)

        return impl


jit.when_compiled(_register_overload)

"""Numbers in the frozen config dataclasses: numpy scalars in, Python numbers stored.

A sweep's ``np.logspace`` value or a number read back from an array is a
numpy scalar, and ``np.float32`` is no ``float`` to ``isinstance``. Every
config calls :func:`store_python_numbers` first thing in its
``__post_init__``, so that:

* numpy scalars, at the top level or inside tuples (``frequency_range``,
  ``encoder_sizes``), are stored as Python ``int`` / ``float`` / ``bool``.
  The range checks that follow then see one kind of number, and a config's
  JSON recipe, repr and hash do not depend on where a value came from;
* a bool, Python's or numpy's, in a number field (annotated ``int``,
  ``float``, their ``Optional``, or inside a ``tuple`` field) is refused by
  name: ``True`` is an int to Python, and would pass as a gain of 1 or a
  step count of 1.

Fields holding arrays (``jax.Array``, ``np.ndarray``), strings, nested
configs and dicts are left as they are: a nested config stores its own
numbers when it is built.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

# Field annotations, as written (every config module uses postponed
# annotations, so ``Field.type`` is this string).
_NUMBER_ANNOTATIONS = frozenset({"int", "float", "Optional[int]", "Optional[float]"})
# Tuples of numbers (ranges, layer sizes, offsets). Not ``Optional[tuple]``:
# TrainConfig.recipe is (name, value) pairs, and a flag's value may be a bool.
_TUPLE_ANNOTATIONS = frozenset({"tuple", "Tuple"})


def _is_bool(v) -> bool:
  return isinstance(v, (bool, np.bool_))


def _as_python(v, as_float=False):
  """A numpy scalar as the Python number it is (a float where ``as_float``:
  the field is annotated float); tuples element by element; anything else
  unchanged."""
  if isinstance(v, np.bool_):
    return bool(v)
  if isinstance(v, np.generic) and isinstance(v, numbers.Real):
    return int(v) if isinstance(v, numbers.Integral) and not as_float else float(v)
  if isinstance(v, tuple) and not hasattr(v, "_fields"):  # not a NamedTuple
    return tuple(_as_python(x) for x in v)
  return v


def _has_bool(v) -> bool:
  if _is_bool(v):
    return True
  return isinstance(v, tuple) and any(_has_bool(x) for x in v)


def store_python_numbers(cfg) -> None:
  """Store ``cfg``'s numpy scalars as Python numbers (in place: ``cfg`` is a
  frozen dataclass in its ``__post_init__``); raise a ValueError naming the
  field for a bool in a number field."""
  for f in dataclasses.fields(cfg):
    v = getattr(cfg, f.name)
    annotation = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
    if annotation in _NUMBER_ANNOTATIONS and _is_bool(v):
      raise ValueError(f"{f.name}={v!r} is invalid: a number is expected, not a bool")
    if annotation in _TUPLE_ANNOTATIONS and _has_bool(v):
      raise ValueError(f"{f.name}={v!r} is invalid: numbers are expected, not bools")
    new = _as_python(v, as_float=annotation in ("float", "Optional[float]"))
    if new is not v:
      object.__setattr__(cfg, f.name, new)

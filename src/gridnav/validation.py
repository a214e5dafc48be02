"""Boundary checks shared by every config: each raises ValueError naming field, value and rule."""

from __future__ import annotations

import ast
import dataclasses
import difflib
import functools
import inspect
import math
import textwrap


def positive_int(name: str, value, maximum: int | None = None) -> int:
    """``value`` as an int >= 1 (and <= maximum)."""
    rule = "an integer >= 1" + (f" and <= {maximum}" if maximum is not None else "")
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}: got {value!r}, allowed {rule}")
    if value < 1 or (maximum is not None and value > maximum):
        raise ValueError(f"{name}: got {value!r}, allowed {rule}")
    return value


def layer_widths(name: str, value) -> tuple[int, ...]:
    """``value`` as a non-empty tuple of layer widths in [1, 4096]."""
    if isinstance(value, str) or not isinstance(value, tuple | list) or not value:
        raise ValueError(f"{name}: got {value!r}, allowed one or more layer widths in [1, 4096]")
    return tuple(positive_int(name, w, 4096) for w in value)


def nonnegative_int(name: str, value) -> int:
    """``value`` as an int >= 0."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name}: got {value!r}, allowed an integer >= 0")
    return value


def finite(name: str, value, low=None, high=None, low_open=False, high_open=False) -> float:
    """``value`` as a finite float inside the given (open or closed) bounds."""
    lo = "(" if low_open or low is None else "["
    hi = ")" if high_open or high is None else "]"
    rule = "a finite number"
    if low is not None or high is not None:
        rule += f" in {lo}{'-inf' if low is None else low}, {'inf' if high is None else high}{hi}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name}: got {value!r}, allowed {rule}")
    v = float(value)
    bad = not math.isfinite(v)
    if low is not None:
        bad |= v <= low if low_open else v < low
    if high is not None:
        bad |= v >= high if high_open else v > high
    if bad:
        raise ValueError(f"{name}: got {value!r}, allowed {rule}")
    return v


def suggest(value, allowed, cutoff: float = 0.6, show=None) -> str:
    """`` (did you mean 'x'?)`` for the allowed name nearest to ``value``, or ``""``; ``show``
    maps the match to what is suggested (e.g. ``random`` -> ``random:SEED``)."""
    near = difflib.get_close_matches(str(value), [str(a) for a in allowed], n=1, cutoff=cutoff)
    if not near:
        return ""
    return f" (did you mean {(show or (lambda x: x))(near[0])!r}?)"


def choice(name: str, value, allowed) -> str:
    """``value`` if it is one of ``allowed``, else an error suggesting the nearest name."""
    if value in allowed:
        return value
    hint = suggest(value, allowed)
    raise ValueError(f"{name}: got {value!r}, allowed one of {', '.join(map(str, allowed))}{hint}")


def from_dict(cls, data: dict, where: str = ""):
    """Build the dataclass ``cls`` from ``data``, refusing unknown keys with a suggestion."""
    if not isinstance(data, dict):
        raise ValueError(f"{where or cls.__name__}: got {data!r}, allowed a table of settings")
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            hint = suggest(key, names)
            prefix = f"{where}." if where else ""
            raise ValueError(f"{prefix}{key}: unknown setting{hint}; allowed {', '.join(names)}")
    return cls(**data)


@functools.cache
def field_docs(cls) -> dict:
    """``{field: its docstring on one line}``, read from the class's source once per class (every
    subcommand's parser lists the same classes, and parsing their source was most of the time
    building the parser took)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:], strict=False):
        named = isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
        if named and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            docs[a.target.id] = " ".join(str(b.value.value).split())
    return docs

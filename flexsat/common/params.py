"""Declared parameters: one field per parameter, with its default, unit, doc and range check.

A parameter set is a frozen dataclass whose fields are declared with :func:`param` and whose
``__post_init__`` calls :func:`validate`; the field's annotation gives its type, its metadata the
range check. That is the one place a value is checked: the Python API, scenario files and the
command line all construct the same object, and every refusal is a :class:`ParameterError`
naming the key, the value and what is allowed.

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Gains:
...     bandwidth: float = param(0.5, "rad/s", "closed-loop bandwidth", check=positive)
...     def __post_init__(self):
...         validate(self)
>>> Gains(bandwidth=2).bandwidth
2.0
>>> Gains(bandwidth=-1)
Traceback (most recent call last):
...
flexsat.common.params.ParameterError: bandwidth = -1: must be > 0 (closed-loop bandwidth, rad/s)

:func:`from_table` builds a set from a mapping (a parsed TOML table), refusing unknown keys with
the closest valid one, and :func:`describe` lists the fields for documentation.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["ParameterError", "param", "validate", "from_table", "describe", "positive", "non_negative", "int_range",
           "LIMITS", "check_truncation", "max_aspect_ratio", "check_aspect_ratio", "between", "magnitude", "require",
           "unit_range", "open_interval", "check_field", "arg_type", "rows"]

Check = Callable[[Any], "str | None"]


class ParameterError(ValueError):
    """A parameter value that cannot be used.

    Parameters
    ----------
    key : str
        The parameter's name, as a user writes it.
    value : object
        The value given.
    reason : str
        What is wrong and what is allowed.
    doc : str, optional
        What the parameter is (and its unit), appended in parentheses.
    """

    def __init__(self, key: str, value: Any, reason: str, doc: str = "") -> None:
        self.key, self.value, self.reason, self.doc = key, value, reason, doc
        super().__init__(f"{key} = {_show(value)}: {reason}" + (f" ({doc})" if doc else ""))


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def param(default: Any, unit: str, doc: str, check: Check | None = None,
          choices: Any = None, key: str | None = None) -> Any:
    """A dataclass field declaring one parameter (once: its default, unit, doc and range).

    Parameters
    ----------
    default : object
        The default value (``None`` where the parameter is optional).
    unit : str
        SI unit (``"-"`` for a pure number, ``""`` for a name or flag).
    doc : str
        What the parameter is, in a few words.
    check : callable, optional
        ``check(value) -> str | None``: an error text for a bad (type-converted) value.
    choices : iterable of str, optional
        The allowed names (a mapping's keys, e.g. a name -> class table).
    key : str, optional
        The name a user writes, when it is not the field's (a flat spacecraft key such as
        ``hub_mass`` for ``Hub.mass``); refusals name it.
    """
    meta = {"unit": unit, "doc": doc, "check": check, "choices": choices}
    if key is not None:
        meta["key"] = key
    return dataclasses.field(default=default, metadata=meta)


# ------------------------------------------------------------------ the model's limits

#: The model's stated limits, in one table: each is a rule checked before any solve, not whatever
#: happens to make LAPACK fail (the README lists them; tests/test_limits.py tests both sides of each).
#:
#: ``terms``: m_t and n_t, the polynomials per direction of Eq. (21).
#: ``modes``: the global modes a reduced model keeps (2 (3 + 200) states keep an LQR design in seconds).
#: ``aspect_ratio_min``: the least L/2b of a panel.
#: ``aspect_ratio_wide_nt``, ``aspect_ratio_coefficient``: the greatest L/2b is
#: ``aspect_ratio_coefficient / n_t**1.5`` for n_t above ``aspect_ratio_wide_nt``, else
#: ``aspect_ratio_max``. A long narrow panel resolved by many width polynomials spreads the
#: eigenvalues of Eq. (27) beyond double precision; measured on Table 2's hub (m_t = 11 and 20,
#: 2b = 0.1 and 2 m), the block and dense solvers agree to 1e-6 up to about twice these values
#: (n_t = 3: L/2b 240; 7: 56; 13: 32; 20: 12) and fail outright not far beyond.
#: ``unit_ranges``: the range each kind of physical parameter is accepted in, wide enough for any
#: spacecraft, narrow enough that the assembled matrices stay finite in double precision.
LIMITS: Mapping[str, Any] = types.MappingProxyType({
    "terms": (1, 40),
    "modes": (0, 200),
    "aspect_ratio_min": 1e-3,
    "aspect_ratio_max": 5000.0,
    "aspect_ratio_wide_nt": 2,
    "aspect_ratio_coefficient": 600.0,
    "unit_ranges": types.MappingProxyType({"m": (1e-6, 1e5), "kg": (1e-6, 1e15), "kg m^2": (1e-6, 1e18),
                                           "Pa": (1e3, 1e17), "kg/m^3": (1e-3, 1e6)}),
})


def check_truncation(mt: Any, nt: Any) -> None:
    """Refuse a truncation (m_t, n_t) outside ``LIMITS["terms"]``.

    Parameters
    ----------
    mt, nt : int
        Length and width polynomials per panel (Eq. 21).

    Raises
    ------
    ParameterError
        Naming ``mt`` or ``nt``.
    """
    lo, hi = LIMITS["terms"]
    for name, value in (("mt", mt), ("nt", nt)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
            raise ParameterError(name, value, f"must be an integer in {lo}..{hi} (polynomial terms of Eq. 21)")


def max_aspect_ratio(nt: int) -> float:
    """The greatest panel aspect ratio L/2b that ``nt`` width polynomials resolve (``LIMITS``).

    Parameters
    ----------
    nt : int
        Width polynomials n_t.
    """
    if nt <= LIMITS["aspect_ratio_wide_nt"]:
        return LIMITS["aspect_ratio_max"]
    return LIMITS["aspect_ratio_coefficient"] / nt**1.5


def check_aspect_ratio(name: str, length: float, width: float, nt: int) -> None:
    """Refuse a panel whose aspect ratio L/2b the basis cannot resolve, before any solve.

    Parameters
    ----------
    name : str
        The panel's length key (``panel_length`` or ``panel_length_left``).
    length, width : float
        L and 2b, m.
    nt : int
        Width polynomials n_t.

    Raises
    ------
    ParameterError
        Naming the key, the aspect ratio and the allowed range at this n_t.
    """
    ratio, lo, hi = length / width, LIMITS["aspect_ratio_min"], max_aspect_ratio(nt)
    if not lo <= ratio <= hi:
        fewer = next((k for k in range(nt - 1, 0, -1) if max_aspect_ratio(k) >= ratio), None)
        hint = f"; n_t = {fewer} resolves it" if ratio > hi and fewer else ""
        raise ParameterError(name, length, f"the aspect ratio L/2b = {ratio:.4g} (2b = {width:g} m) must be in "
                             f"[{lo:g}, {hi:.4g}] with n_t = {nt} width polynomials{hint}", "panel length, m")


# ------------------------------------------------------------------ range checks


def positive(value: Any) -> str | None:
    """A check: every number > 0.

    Parameters
    ----------
    value : float or tuple of float
    """
    return None if all(v > 0 for v in _flat(value)) else "must be > 0"


def non_negative(value: Any) -> str | None:
    """A check: every number >= 0.

    Parameters
    ----------
    value : float or tuple of float
    """
    return None if all(v >= 0 for v in _flat(value)) else "must be >= 0"


def int_range(lo: int, hi: int) -> Check:
    """A check: lo <= value <= hi.

    Parameters
    ----------
    lo, hi : int
        The bounds, inclusive.
    """
    def check(value: Any) -> str | None:
        return None if lo <= value <= hi else f"must be in {lo}..{hi}"

    check.range = (lo, hi, False, False)  # type: ignore[attr-defined]
    return check


def between(lo: float, hi: float, open_lo: bool = False, open_hi: bool = False, also: Check | None = None,
            note: str = "") -> Check:
    """A check: every number in [lo, hi] (``open_lo``, ``open_hi``: without that bound itself): a
    physical range, not a sign.

    The bounds are what a spacecraft can have, generously: a value beyond them is a typing error
    (a unit, a sign, an exponent), and keeps ``math.sin``, ``int()``, buffer sizes and squares in
    the numbers they can take. The range is declared here once and listed by :func:`describe`
    (``check.range = (lo, hi, open_lo, open_hi)``).

    Parameters
    ----------
    lo, hi : float
        The bounds, in the parameter's unit.
    open_lo, open_hi : bool
        Exclude ``lo`` (e.g. a rate that must be > 0) or ``hi`` itself.
    also : callable, optional
        A further check of a value inside the range (an order, a norm, a shape): its text or None.
    note : str
        Why the range is what it is, appended to the refusal.

    >>> between(0, 10, open_lo=True)(0.0)
    'must be in (0, 10]'
    >>> between(-1, 1)((0.5, -0.5, 0.0)) is None
    True
    >>> between(0, 1, open_hi=True, note="a damping ratio")(1.0)
    'must be in [0, 1) (a damping ratio)'
    """
    text = f"must be in {'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}" + (f" ({note})" if note
                                                                                            else "")

    def check(value: Any) -> str | None:
        ok = all((v > lo if open_lo else v >= lo) and (v < hi if open_hi else v <= hi) for v in _flat(value))
        if not ok:
            return text
        return also(value) if also is not None else None

    check.range = (lo, hi, open_lo, open_hi)  # type: ignore[attr-defined]
    return check


def rows(*columns: tuple[str, str, Check], also: Check | None = None) -> Check:
    """A check for a table of rows (a list of lists): one ``(name, unit, check)`` per column, each
    column's check a :func:`between` (so every column has a declared range and unit, listed by
    :func:`describe` as ``columns``).

    Parameters
    ----------
    *columns : tuple of (str, str, callable)
        Each column's name, unit and check.
    also : callable, optional
        A further check of a table whose every value is inside its column's range (e.g. an order).

    >>> rows(("t", "s", between(0, 10)), ("T", "N m", between(-1, 1)))(((0.0, 2.0),))
    'column T = 2.0: must be in [-1, 1] (N m)'
    """
    def check(value: Any) -> str | None:
        for row in value:
            if len(row) != len(columns):
                return f"each row must be [{', '.join(c[0] for c in columns)}]"
            for v, (name, unit, column) in zip(row, columns, strict=True):
                problem = column(v)
                if problem:
                    return f"column {name} = {v!r}: {problem} ({unit})"
        return also(value) if also is not None else None

    check.columns = tuple({"name": n, "unit": u, "range": getattr(c, "range", None)}  # type: ignore[attr-defined]
                          for n, u, c in columns)
    return check


def unit_range(unit: str) -> Check:
    """A check: every number within the range ``LIMITS["unit_ranges"]`` accepts for its unit.

    Parameters
    ----------
    unit : str
        "m", "kg", "kg m^2", "Pa" or "kg/m^3".
    """
    return between(*LIMITS["unit_ranges"][unit])


def open_interval(lo: float, hi: float) -> Check:
    """A check: lo < value < hi, both ends excluded (e.g. a Poisson ratio in (-1, 0.5)).

    Parameters
    ----------
    lo, hi : float
        The bounds, excluded.
    """
    text = f"must be in the open interval ({lo:g}, {hi:g})"

    def check(value: Any) -> str | None:
        return None if all(lo < v < hi for v in _flat(value)) else text

    return check


def magnitude(hi: float) -> Check:
    """A check: every component of a signed value (a torque, a rate) in [-hi, hi].

    Parameters
    ----------
    hi : float
        The largest magnitude, in the parameter's unit.
    """
    return between(-hi, hi)


#: A check: 0 < value < 1 (a fraction).
open_unit_interval = between(0, 1, open_lo=True, open_hi=True)


def _flat(value: Any) -> list:
    if isinstance(value, tuple):
        return [w for v in value for w in _flat(v)]
    return [value]


# ------------------------------------------------------------------ type conversion


def _number(value: Any) -> float | None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@functools.cache
def _parts(hint: Any) -> tuple[Any, tuple]:
    """``typing.get_origin(hint), typing.get_args(hint)`` (memoised: a scenario's sections validate ~50 fields)."""
    return typing.get_origin(hint), typing.get_args(hint)


def _convert(value: Any, hint: Any, depth: int = 0) -> Any:
    """``value`` as type ``hint`` or raise ``TypeError`` with what was expected."""
    if depth > 4:
        raise TypeError("too deeply nested")
    if hint is float and type(value) is float and math.isfinite(value):  # the common case, as _number gives it
        return value
    origin, args = _parts(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        expected = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _convert(value, option, depth + 1)
            except TypeError as exc:
                expected.append(str(exc))
        raise TypeError(" or ".join(expected))
    if hint is float:
        number = _number(value)
        if number is None:
            raise TypeError("a finite number")
        return number
    if hint is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise TypeError("an integer")
        return int(value)
    if hint is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError("true or false")
        return bool(value)
    if hint is str:
        if not isinstance(value, str):
            raise TypeError("a string")
        return value
    if origin is tuple:
        return _convert_tuple(value, args, depth)
    raise AssertionError(f"unsupported parameter type {hint!r}")  # pragma: no cover - a schema error


def _convert_tuple(value: Any, args: tuple, depth: int) -> tuple:
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        raise TypeError(_tuple_name(args))
    items = list(value)
    if len(args) == 2 and args[1] is Ellipsis:
        if not items:
            raise TypeError(_tuple_name(args))
        try:
            return tuple(_convert(v, args[0], depth + 1) for v in items)
        except TypeError:
            raise TypeError(_tuple_name(args)) from None
    if len(items) != len(args):
        raise TypeError(_tuple_name(args))
    try:
        return tuple(_convert(v, a, depth + 1) for v, a in zip(items, args, strict=True))
    except TypeError:
        raise TypeError(_tuple_name(args)) from None


def _tuple_name(args: tuple) -> str:
    if len(args) == 2 and args[1] is Ellipsis:
        inner = "lists of numbers" if typing.get_origin(args[0]) is tuple else "numbers"
        return f"a list of {inner}"
    words = {2: "two", 3: "three"}
    return f"a list of {words.get(len(args), len(args))} numbers"


# ------------------------------------------------------------------ the parameter set


@functools.cache
@typing.no_type_check
def _hints(cls: type) -> dict[str, Any]:
    """The class's resolved annotations (cached: resolving them takes ~0.4 ms, each instance built)."""
    return typing.get_type_hints(cls)


def validate(obj: Any) -> None:
    """Convert and check every declared field of a frozen dataclass, in place.

    Call it from ``__post_init__``. Each value is converted to its annotated type (numpy scalars
    and lists are accepted, tuples stored), then checked against its ``choices`` and ``check``.

    Parameters
    ----------
    obj : dataclass instance
        The parameter set being constructed.

    Raises
    ------
    ParameterError
        Naming the first field that is wrong.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        if "unit" in f.metadata:
            object.__setattr__(obj, f.name, _checked(f, hints[f.name], getattr(obj, f.name)))


def _checked(f: dataclasses.Field, hint: Any, value: Any, key: str | None = None) -> Any:
    """``value`` converted to the field's type and checked against its choices and range."""
    key = key or f.metadata.get("key", f.name)
    try:
        converted = _convert(value, hint)
    except TypeError as exc:
        raise ParameterError(key, value, f"expected {exc}", _doc(f)) from None
    choices = f.metadata["choices"]
    if choices is not None and converted is not None and converted not in tuple(choices):
        raise ParameterError(key, value, f"must be one of {', '.join(map(str, choices))}", _doc(f))
    check = f.metadata["check"]
    if check is not None and converted is not None:
        problem = check(converted)
        if problem:
            raise ParameterError(key, value, problem, _doc(f))
    return converted


def _field(cls: type, name: str) -> dataclasses.Field:
    for f in dataclasses.fields(cls):
        if f.name == name and "unit" in f.metadata:
            return f
    raise AssertionError(f"{cls.__name__} declares no parameter {name!r}")  # pragma: no cover - a schema error


def check_field(cls: type, name: str, value: Any, key: str | None = None) -> Any:
    """One value checked against a declared field of a parameter set, without building the set.

    Parameters
    ----------
    cls : type
        A frozen dataclass declared with :func:`param` fields.
    name : str
        The field.
    value : object
    key : str, optional
        The name to refuse it under (default: the field's ``key``, else its name).

    Returns
    -------
    The value converted to the field's type.

    Raises
    ------
    ParameterError
        As :func:`validate` would for that field.
    """
    return _checked(_field(cls, name), _hints(cls)[name], value, key)


def field_key(f: dataclasses.Field) -> str:
    """The name a user writes for a declared field (its ``key``, else its name).

    Parameters
    ----------
    f : dataclasses.Field
    """
    return f.metadata.get("key", f.name)


def arg_type(cls: type, name: str, key: str | None = None) -> Callable[[str], Any]:
    """An argparse ``type=`` for a declared field: the text parsed to the field's type (a comma list
    for a tuple) and checked by the field's own declaration, so a command-line bound cannot differ
    from the Python and the scenario-file bound.

    Parameters
    ----------
    cls : type
        A frozen dataclass declared with :func:`param` fields.
    name : str
        The field.
    key : str, optional
        The name to refuse it under (default: the field's ``key``, else its name).

    >>> from flexsat.structure.spacecraft import Panel
    >>> arg_type(Panel, "length")("4")
    4.0
    >>> arg_type(Panel, "length")("-4")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: panel_length = -4.0: must be in [1e-06, 100000] (panel length L, m)
    """
    import argparse

    hint = _hints(cls)[name]

    def parse(text: str) -> Any:
        try:
            return check_field(cls, name, _parse_text(text, hint), key)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = name  # argparse names the type in its own messages
    return parse


def _parse_text(text: str, hint: Any) -> Any:
    """Command-line text as the numbers a field of type ``hint`` takes (the text itself when it is none)."""
    def number(part: str) -> Any:
        part = part.strip()
        try:
            return int(part)
        except ValueError:
            pass
        try:
            return float(part)
        except ValueError:
            return part

    kinds = set(typing.get_args(hint)) | {hint}
    if str in kinds:
        return text
    if "," in text or not ({float, int} & kinds):
        return [number(p) for p in text.split(",")]
    return number(text)


def _doc(f: dataclasses.Field) -> str:
    unit = f.metadata["unit"]
    return f.metadata["doc"] + (f", {unit}" if unit and unit != "-" else "")


def require(name: str, value: Any, kind: type | tuple[type, ...], optional: bool = False) -> None:
    """Check a public function's argument type at the boundary (not deep inside, as an AttributeError).

    Parameters
    ----------
    name : str
        The argument's name, as the caller wrote it.
    value : object
    kind : type or tuple of type
        What is accepted.
    optional : bool
        Accept None too.

    Raises
    ------
    ParameterError
        Naming the argument, the value and the type expected.

    >>> require("spacecraft", "x", int)
    Traceback (most recent call last):
    ...
    flexsat.common.params.ParameterError: spacecraft = 'x': must be a int, not str
    """
    if optional and value is None:
        return
    if not isinstance(value, kind):
        names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
        raise ParameterError(name, value, f"must be a {names}{' or None' if optional else ''}, "
                                          f"not {type(value).__name__}")


def field_names(cls: type) -> tuple[str, ...]:
    """The declared parameter names of a parameter set class, in order."""
    return tuple(f.name for f in dataclasses.fields(cls) if "unit" in f.metadata)


def unknown_key(key: str, allowed: typing.Iterable[str]) -> str:
    """The error text for an unknown key, with the closest allowed one."""
    allowed = list(allowed)
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown key{hint} (allowed: {', '.join(allowed)})"


def from_table(cls: type, table: Mapping[str, Any], **fixed: Any) -> Any:
    """A parameter set from a mapping of its field names (a parsed TOML table).

    Parameters
    ----------
    cls : type
        A frozen dataclass declared with :func:`param` fields.
    table : mapping
        Values by field name; absent fields take their default.
    **fixed
        Values supplied by the caller rather than the table (not parameters a user sets).

    Raises
    ------
    ParameterError
        For an unknown key (with the closest valid name) or a value its field refuses.
    """
    if not isinstance(table, Mapping):
        raise ParameterError("section", table, "must be a table of key = value")
    names = field_names(cls)
    for key in table:
        if key not in names:
            raise ParameterError(key, table[key], unknown_key(key, names))
    return cls(**dict(table), **fixed)


def describe(cls: type) -> list[dict[str, Any]]:
    """The declared fields of a parameter set: name, default, unit, doc, choices, range
    ``(lo, hi, open_lo, open_hi)`` (see :func:`between`; None for a name or flag) and, for a table
    of rows, its columns (each a name, unit and range; see :func:`rows`).

    Parameters
    ----------
    cls : type
        A frozen dataclass declared with :func:`param` fields.
    """
    out = []
    for f in dataclasses.fields(cls):
        if "unit" in f.metadata:
            choices = f.metadata["choices"]
            out.append({"name": f.name, "default": f.default, "unit": f.metadata["unit"],
                        "doc": f.metadata["doc"], "choices": tuple(choices) if choices is not None else None,
                        "range": getattr(f.metadata["check"], "range", None),
                        "columns": getattr(f.metadata["check"], "columns", None)})
    return out


def as_dict(obj: Any) -> dict[str, Any]:
    """The declared fields of a parameter set as JSON-ready values (tuples as lists)."""
    def plain(v: Any) -> Any:
        return [plain(w) for w in v] if isinstance(v, tuple) else v

    return {name: plain(getattr(obj, name)) for name in field_names(type(obj))}

"""Field constraints declared once, next to each dataclass field, and one validator that applies them all.

A typed file's dataclass declares ``x: float = checked(0.01, positive())``; ``validate(obj)`` walks the
(possibly nested) dataclass after loading and ``--set`` overrides and raises an IdseError that names the dotted
path of the first bad field, e.g. ``trajectory.duration_s: must be a positive finite number, got nan``.
Cross-field rules live in a dataclass method ``check_fields(self)`` that yields ``(relative_path, problem)``.
"""

import dataclasses
import math
from collections.abc import Callable, Iterator
from typing import Any

from models.errors import IdseError


def show(value: Any) -> str:
    """A value as a user typed it: 'nan', '1e+09', "'abc'" (never ``np.float64(nan)``)."""
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, (int, float)) or hasattr(value, "__float__") and not isinstance(value, str):
        try:
            f = float(value)
        except (TypeError, ValueError):
            return repr(value)
        if float(f).is_integer() and abs(f) < 1e15 and not isinstance(value, float):
            return str(int(f))
        return repr(f)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(show(v) for v in value) + "]"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class Check:
    """One constraint: ``problem(value)`` is None when it holds, else what the value must be."""

    def __init__(self, test: Callable[[Any], bool], must: str) -> None:
        self.test, self.must = test, must

    def problem(self, value: Any) -> str | None:
        try:
            ok = bool(self.test(value))
        except (TypeError, ValueError, OverflowError):
            ok = False
        return None if ok else f"must be {self.must}, got {show(value)}"

    def __and__(self, other: "Check") -> "Check":
        return Check(lambda v: self.test(v) and other.test(v), f"{self.must} and {other.must}")


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def finite() -> Check:
    return Check(_number, "a finite number")


def positive() -> Check:
    return Check(lambda v: _number(v) and v > 0, "a positive finite number")


def non_negative() -> Check:
    return Check(lambda v: _number(v) and v >= 0, "zero or a positive finite number")


def in_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False, unit: str = "") -> Check:
    """lo <= v <= hi (either end open if asked); ``unit`` is shown in the message."""
    left, right = ("(" if lo_open else "["), (")" if hi_open else "]")

    def test(v: Any) -> bool:
        return _number(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)

    return Check(test, f"in {left}{show(lo)}, {show(hi)}{right}{' ' + unit if unit else ''}")


def at_most(hi: float, unit: str = "") -> Check:
    return Check(lambda v: _number(v) and v <= hi, f"at most {show(hi)}{' ' + unit if unit else ''}")


def integer(lo: int | None = None, hi: int | None = None) -> Check:
    """A whole number, within [lo, hi] where given."""

    def test(v: Any) -> bool:
        return (isinstance(v, int) and not isinstance(v, bool) and (lo is None or v >= lo)
                and (hi is None or v <= hi))

    span = "" if lo is None and hi is None else (
        f" in {lo}..{hi}" if lo is not None and hi is not None else (f" >= {lo}" if lo is not None else f" <= {hi}"))
    return Check(test, f"a whole number{span}")


def one_of(*choices: Any) -> Check:
    return Check(lambda v: v in choices, "one of " + ", ".join(str(c) for c in choices))


def non_empty() -> Check:
    return Check(lambda v: len(v) > 0, "non-empty")


def each(check: Check) -> Check:
    """Every item of a list (or value of a mapping) satisfies ``check``."""

    def test(v: Any) -> bool:
        items = v.values() if isinstance(v, dict) else v
        return all(check.test(x) for x in items)

    return Check(test, f"a list whose every item is {check.must}")


def checked(default: Any = dataclasses.MISSING, *checks: Check, default_factory: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with its constraints: ``x: float = checked(0.01, positive())``."""
    kwargs: dict[str, Any] = {"metadata": {"checks": checks}}
    if default_factory is not dataclasses.MISSING:
        kwargs["default_factory"] = default_factory
    else:
        kwargs["default"] = default
    return dataclasses.field(**kwargs)


def field_problems(obj: Any, path: str = "") -> Iterator[tuple[str, str]]:
    """Every ``(dotted_path, problem)`` of ``obj``: declared field checks, then ``check_fields`` rules, depth first."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            where = f"{path}.{f.name}" if path else f.name
            for check in f.metadata.get("checks", ()):
                problem = check.problem(value)
                if problem:
                    yield where, problem
                    break
            else:
                yield from field_problems(value, where)
        rules = getattr(obj, "check_fields", None)
        if callable(rules):
            for rel, problem in rules():
                yield (f"{path}.{rel}" if path else rel), problem
    elif isinstance(obj, (list, tuple)):
        for i, item in enumerate(obj):
            yield from field_problems(item, f"{path}[{i}]")
    elif isinstance(obj, dict):
        for key, item in obj.items():
            yield from field_problems(item, f"{path}.{key}" if path else str(key))


def validate(obj: Any, path: str = "") -> None:
    """Raise an IdseError naming the first bad field of ``obj`` (prefixed by ``path``)."""
    for where, problem in field_problems(obj, path):
        raise IdseError(f"{where}: {problem}")

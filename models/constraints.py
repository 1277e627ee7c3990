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


def _float_text(f: float) -> str:
    """Shortest text that reads back as ``f``, in exponent form for very large or small magnitudes (1e+09)."""
    text = repr(f)
    if "e" in text or not math.isfinite(f) or f == 0 or 1e-4 <= abs(f) < 1e6:
        return text
    for digits in range(17):
        short = f"{f:.{digits}e}"
        if float(short) == f:
            return short
    return text


def show(value: Any) -> str:
    """A value as a user typed it: 'nan', '1e+09', "'abc'" (never ``np.float64(nan)``); long text is cut."""
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, (int, float)) or hasattr(value, "__float__") and not isinstance(value, (str, bytes)):
        try:
            f = float(value)
        except (TypeError, ValueError, OverflowError):
            return repr(value)[:80]
        if isinstance(value, int) or (not isinstance(value, float) and f.is_integer() and abs(f) < 1e15):
            text = str(int(value)) if isinstance(value, int) else str(int(f))
            return text if len(text) <= 40 else f"{text[:12]}...({len(text)} digits)"
        return _float_text(f)
    if isinstance(value, (list, tuple)):
        items = [show(v) for v in value[:8]]
        return "[" + ", ".join(items) + (", ..." if len(value) > 8 else "") + "]"
    if isinstance(value, dict):
        items = [f"{k}: {show(v)}" for k, v in list(value.items())[:8]]
        return "{" + ", ".join(items) + (", ..." if len(value) > 8 else "") + "}"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class Check:
    """One constraint: ``problem(value)`` is None when it holds, else what the value must be.

    ``must`` is the text after "must be"; a callable gives it late (e.g. a list of registered names).
    """

    def __init__(self, test: Callable[[Any], bool], must: "str | Callable[[], str]",
                 shown: Callable[[Any], str] = show) -> None:
        self.test, self._must, self._shown = test, must, shown

    @property
    def must(self) -> str:
        return self._must() if callable(self._must) else self._must

    def problem(self, value: Any) -> str | None:
        try:
            ok = bool(self.test(value))
        except (TypeError, ValueError, OverflowError, AttributeError, KeyError):
            ok = False
        if ok:
            return None
        try:
            got = self._shown(value)
        except (TypeError, ValueError, AttributeError):
            got = show(value)
        return f"must be {self.must}, got {got}"

    def __and__(self, other: "Check") -> "Check":
        return Check(lambda v: self.test(v) and other.test(v), lambda: f"{self.must} and {other.must}")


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

    return Check(test, f"in {left}{_bound(lo)}, {_bound(hi)}{right}{' ' + unit if unit else ''}")


def _bound(x: float) -> str:
    """A limit as a person writes it: 0, 100, 0.01, 1e+06."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e6 else f"{float(x):.4g}"


def at_most(hi: float, unit: str = "") -> Check:
    return Check(lambda v: _number(v) and v <= hi, f"at most {_bound(hi)}{' ' + unit if unit else ''}")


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


def one_of_late(names: Callable[[], Any]) -> Check:
    """One of a set known only at validation time (e.g. control schemes that a plugin registers)."""
    return Check(lambda v: isinstance(v, str) and v in list(names()), lambda: "one of " + ", ".join(names()))


def non_empty() -> Check:
    return Check(lambda v: len(v) > 0, "non-empty")


def text(max_len: int = 200, allow_empty: bool = True) -> Check:
    """A string of at most ``max_len`` characters without control characters (it ends up in names and files)."""

    def test(v: Any) -> bool:
        return (isinstance(v, str) and len(v) <= max_len and (allow_empty or v != "")
                and not any(ord(c) < 32 or c == "\x7f" for c in v))

    return Check(test, f"{'' if allow_empty else 'non-empty '}text of at most {max_len} characters without control "
                       "characters")


def file_or_empty() -> Check:
    """'' or the path of an existing regular file (relative paths are resolved before validation)."""
    import os

    return Check(lambda v: v == "" or os.path.isfile(v), "an existing file (or empty)")


def length(lo: int, hi: int | None = None) -> Check:
    """A list with lo..hi items (exactly lo when hi is None)."""
    hi_ = lo if hi is None else hi
    span = str(lo) if lo == hi_ else f"{lo} to {hi_}"
    return Check(lambda v: isinstance(v, (list, tuple, dict)) and lo <= len(v) <= hi_, f"a list of {span} items",
                 shown=lambda v: f"{len(v)}")


def vector(*sizes: int, allow_empty: bool = False) -> Check:
    """A list of finite numbers with one of ``sizes`` entries (or none, if ``allow_empty``)."""
    allowed = ((0,) if allow_empty else ()) + sizes
    contiguous = len(sizes) > 2 and list(sizes) == list(range(sizes[0], sizes[-1] + 1))
    names = f"{sizes[0]} to {sizes[-1]}" if contiguous else " or ".join(str(n) for n in sizes)

    def test(v: Any) -> bool:
        return isinstance(v, (list, tuple)) and len(v) in allowed and all(_number(x) for x in v)

    return Check(test, ("empty or " if allow_empty else "") + f"a list of {names} finite numbers")


def each(check: Check) -> Check:
    """Every item of a list (or value of a mapping) satisfies ``check``."""

    def test(v: Any) -> bool:
        items = v.values() if isinstance(v, dict) else v
        return all(check.test(x) for x in items)

    combined = Check(test, lambda: f"a list whose every item is {check.must}")
    combined.item = check  # field_problems names the first bad item by its index or key
    return combined


def checked(default: Any = dataclasses.MISSING, *checks: Check, default_factory: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with its constraints: ``x: float = checked(0.01, positive())``, or with a factory
    ``v: list[float] = checked(each(finite()), default_factory=list)``."""
    if isinstance(default, Check):
        default, checks = dataclasses.MISSING, (default, *checks)
    kwargs: dict[str, Any] = {"metadata": {"checks": checks}}
    if default_factory is not dataclasses.MISSING:
        kwargs["default_factory"] = default_factory
    else:
        kwargs["default"] = default
    return dataclasses.field(**kwargs)


def _first_item_problem(check: Check, value: Any, where: str) -> tuple[str, str] | None:
    """For an ``each`` check: (path of the first bad item, its problem), e.g. ``controller.gains.kp[1]``."""
    item = getattr(check, "item", None)
    if item is None or not isinstance(value, (list, tuple, dict)):
        return None
    pairs = value.items() if isinstance(value, dict) else enumerate(value)
    for key, x in pairs:
        problem = item.problem(x)
        if problem:
            inner = _first_item_problem(item, x, f"{where}.{key}" if isinstance(value, dict) else f"{where}[{key}]")
            return inner or ((f"{where}.{key}" if isinstance(value, dict) else f"{where}[{key}]"), problem)
    return None


def field_problems(obj: Any, path: str = "") -> Iterator[tuple[str, str]]:
    """Every ``(dotted_path, problem)`` of ``obj``: declared field checks, then ``check_fields`` rules, depth first."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            where = f"{path}.{f.name}" if path else f.name
            # Nested fields first: links[0].mass says more than "links: must be a list of 6 items".
            yield from field_problems(value, where)
            for check in f.metadata.get("checks", ()):
                problem = check.problem(value)
                if problem:
                    yield _first_item_problem(check, value, where) or (where, problem)
                    break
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

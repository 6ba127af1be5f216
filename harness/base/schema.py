"""Schemas of the bench's files: the types, bounds and lengths a scenario, a study or a
system declares, checked by pydantic.

Scenarios and controller specs stay frozen dataclasses (``dataclasses.replace`` makes the
runs of a sweep); their fields are annotated with the constrained types below, and
:func:`validate` builds one from parsed TOML with every check pydantic does: unknown keys
forbidden, numbers finite (a bool or a string is not a number), bounds, fixed lengths,
choices as ``Literal``. A failure is a :class:`~harness.base.errors.ScenarioError` that names the
file and the key path of every problem (``study.toml: perturb.gain_rel: must be < 1, got 2``).
"""
from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PydanticUserError,
    TypeAdapter,
    ValidationError,
)

from harness.base.errors import ScenarioError

__all__ = ["Finite", "Positive", "NonNeg", "Fraction", "Int", "PosInt", "NonNegInt", "Vec2", "Vec3", "Vec4",
           "PosVec3", "PosVec4", "Interval", "PosInterval", "NonNegInterval", "Threshold", "FORBID", "validate",
           "check", "check_value", "schema_error"]

#: the configuration of every schema: no key the schema does not declare
FORBID = ConfigDict(extra="forbid")

# -- numbers: strict (True and "1" are not numbers), finite ----------------------------------
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNeg = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
#: a relative perturbation: 0 <= a < 1
Fraction = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, lt=1)]
Int = Annotated[int, Field(strict=True)]
PosInt = Annotated[int, Field(strict=True, ge=1)]
NonNegInt = Annotated[int, Field(strict=True, ge=0)]

# -- fixed-length vectors (a TOML list becomes a tuple) -----------------------------------------
Vec2 = Annotated[tuple[Finite, ...], Field(min_length=2, max_length=2)]
Vec3 = Annotated[tuple[Finite, ...], Field(min_length=3, max_length=3)]
Vec4 = Annotated[tuple[Finite, ...], Field(min_length=4, max_length=4)]
PosVec3 = Annotated[tuple[Positive, ...], Field(min_length=3, max_length=3)]
PosVec4 = Annotated[tuple[Positive, ...], Field(min_length=4, max_length=4)]


def _low_below_high(v: tuple[float, float]) -> tuple[float, float]:
    if not v[0] < v[1]:
        raise ValueError("low must be below high")
    return v


def _not_nan(v: float) -> float:
    if v != v:
        raise ValueError("must be a number or ±inf, got nan")
    return v


#: a default threshold: any number, or ±inf for a quantity reported but not gated
Threshold = Annotated[float, Field(strict=True), AfterValidator(_not_nan)]
#: ``[low, high]`` with low < high
Interval = Annotated[tuple[Finite, Finite], AfterValidator(_low_below_high)]
#: ``[low, high]`` with 0 < low < high
PosInterval = Annotated[tuple[Positive, Positive], AfterValidator(_low_below_high)]
#: ``[low, high]`` with 0 <= low < high
NonNegInterval = Annotated[tuple[NonNeg, NonNeg], AfterValidator(_low_below_high)]


@functools.lru_cache(maxsize=None)
def _adapter(tp: Any) -> TypeAdapter:
    return TypeAdapter(tp)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def _key(loc: tuple, rename: dict[str, str]) -> str:
    """A pydantic location as the file's key path: union branches dropped, list items as [i]."""
    parts: list[str] = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        elif not any(ch in p for ch in "[-") and p not in ("float", "int", "str", "bool", "none"):
            parts.append(("." if parts else "") + p)
    key = "".join(parts)
    head = key.split(".", 1)[0].split("[", 1)[0]
    return rename.get(head, head) + key[len(head):] if head in rename else key


def _fields(tp: Any) -> dict[str, Any]:
    """Field name -> annotation of a schema (dataclass or pydantic model); {} for other types."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return {k: f.annotation for k, f in tp.model_fields.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        hints = _hints(tp)
        return {f.name: hints[f.name] for f in dataclasses.fields(tp)}
    return {}


def _allowed(tp: Any, loc: tuple) -> list[str]:
    """The keys the schema ``tp`` declares at ``loc`` (for an unknown key's message)."""
    for p in loc[:-1]:
        tp = _fields(tp).get(p) if isinstance(p, str) else None
        while typing.get_origin(tp) is Annotated:
            tp = typing.get_args(tp)[0]
    return sorted(_fields(tp))


def _wording(err: Any, tp: Any, top: tuple[set[str], set[str]]) -> str:
    kind, msg, loc = err["type"], err["msg"], err["loc"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        allowed = set(_allowed(tp, loc))
        if len(loc) == 1:
            allowed = (allowed - top[0]) | top[1]
        return "unknown key" + (f"; allowed: {', '.join(sorted(allowed))}" if allowed else "")
    if kind == "missing":
        return "missing key"
    if kind == "value_error":
        msg = msg.removeprefix("Value error, ")
    elif kind == "literal_error":
        msg = msg.replace("Input should be", "must be")
    else:
        msg = (msg.replace("Input should be", "must be").replace("Tuple should have", "must have")
               .replace("List should have", "must have").replace(" after validation", ""))
    return f"{msg[:1].lower()}{msg[1:]}, got {err['input']!r}"


def schema_error(exc: ValidationError, source: str, tp: Any = None, rename: dict[str, str] | None = None,
                 prefix: str = "", hidden: set[str] | frozenset[str] = frozenset(),
                 extra: set[str] | frozenset[str] = frozenset()) -> ScenarioError:
    """One :class:`ScenarioError` naming ``source`` and the key path of every problem in ``exc``."""
    rename = rename or {}
    seen: dict[str, list[str]] = {}
    for err in exc.errors():
        key = prefix + _key(err["loc"], rename)
        words = seen.setdefault(key, [])
        w = _wording(err, tp, (set(hidden), set(extra)))
        if w not in words:
            words.append(w)                         # a union reports each of its branches
    return ScenarioError(f"{source}: " + "; ".join(f"{k}: {' or '.join(w)}" if k else " or ".join(w)
                                                   for k, w in seen.items()))


def validate(tp: Any, data: Any, source: str, rename: dict[str, str] | None = None, prefix: str = "",
             hidden: set[str] | frozenset[str] = frozenset(), extra: set[str] | frozenset[str] = frozenset()) -> Any:
    """Build an instance of the schema ``tp`` (a dataclass or pydantic model) from ``data``.

    Parameters
    ----------
    tp : type
        The schema.
    data : dict
        Parsed TOML.
    source : str
        The file, named by every error.
    rename : dict, optional
        Field name -> key path in the file (a scenario's ``q0`` is ``initial.q``).
    prefix : str
        Key path of ``data`` in the file (``"region."``).
    hidden, extra : set of str
        Top-level fields an unknown key's message does not offer (set by the parser, not the
        file), and keys it offers besides the fields (tables the parser reads itself).

    Raises
    ------
    ScenarioError
        Naming the file and the key path of each problem.
    """
    try:
        return _adapter(tp).validate_python(data)
    except ValidationError as exc:
        raise schema_error(exc, source, tp, rename, prefix, hidden, extra) from None
    except PydanticUserError as exc:        # an annotation pydantic cannot resolve or check
        why = str(exc).splitlines()[0]
        try:
            _hints(tp)                          # names the annotation that does not resolve
        except Exception as hint:               # NameError, TypeError ... raised by the user's annotations
            why = f"{type(hint).__name__}: {hint}"
        raise ScenarioError(f"{source}: the schema {getattr(tp, '__name__', tp)} cannot be built: {why}") from None


def check(tp: Any, value: Any, source: str, key: str) -> Any:
    """Check one value at the key path ``key`` against the type ``tp``; returns it validated."""
    try:
        return _adapter(tp).validate_python(value)
    except ValidationError as exc:
        raise schema_error(exc, source, prefix=key) from None


def check_value(cls: type, name: str, value: Any, source: str, key: str) -> Any:
    """Check one value against the field ``name`` of the schema ``cls`` (a swept value)."""
    return check(_hints(cls)[name], value, source, key)

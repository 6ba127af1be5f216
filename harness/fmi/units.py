"""Modelica unit strings (``"N.m.s/rad"``, ``"kg.m2"``) to SI base-unit exponents.

Used for the FMI ``UnitDefinitions`` and for unit checks when a controller binds to an FMU.
"""
from __future__ import annotations

import re
from functools import lru_cache

#: base units in the order of FMI's ``BaseUnit`` attributes
BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

_DERIVED: dict[str, dict[str, int]] = {
    "kg": {"kg": 1}, "g": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1},
    "mol": {"mol": 1}, "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "Pa": {"kg": 1, "m": -1, "s": -2}, "Hz": {"s": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
}
_FACTORS = {"g": 1e-3}
_TOKEN = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


__all__ = ["BASE", "base_units", "base_unit_attributes", "same_dimension"]


@lru_cache(maxsize=None)
def base_units(unit: str) -> tuple[tuple[int, ...], float]:
    """Exponents of :data:`BASE` and the factor to SI of a Modelica unit string.

    Raises
    ------
    ValueError
        If the string is not a unit this parser knows.
    """
    exps = dict.fromkeys(BASE, 0)
    factor = 1.0
    unit = unit.strip()
    if unit in ("", "1"):
        return tuple(exps.values()), factor
    num, _, den = unit.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        if not part or part == "1":
            continue
        for tok in part.split("."):
            mt = _TOKEN.match(tok)
            if not mt or mt.group(1) not in _DERIVED:
                raise ValueError(f"unknown unit {tok!r} in {unit!r}")
            power = int(mt.group(2) or 1) * sign
            for b, e in _DERIVED[mt.group(1)].items():
                exps[b] += e * power
            factor *= _FACTORS.get(mt.group(1), 1.0) ** power
    return tuple(exps.values()), factor


def base_unit_attributes(unit: str) -> dict[str, str]:
    """The attributes of a ``BaseUnit`` element for ``unit``: each non-zero exponent of
    :data:`BASE`, and ``factor`` when it is not 1 (FMI's ``UnitDefinitions`` and SSP's
    ``ssc:Unit`` write the same)."""
    exps, factor = base_units(unit)
    attrs = {b: str(e) for b, e in zip(BASE, exps) if e}
    if factor != 1.0:
        attrs["factor"] = repr(float(factor))
    return attrs


def same_dimension(a: str, b: str, ignore_rad: bool = False) -> bool:
    """True when two unit strings describe the same physical dimension and scale."""
    ea, fa = base_units(a)
    eb, fb = base_units(b)
    if ignore_rad:
        ea, eb = ea[:-1], eb[:-1]
    return ea == eb and abs(fa - fb) <= 1e-12 * max(abs(fa), abs(fb))

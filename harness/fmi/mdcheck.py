"""Checks an FMU archive and its modelDescription.xml before the bench trusts either.

Two kinds of hostile or broken input are refused here, each by name:

* **archives** whose members would expand past a limit (a zip bomb: gigabytes from a few
  kB), that have too many members, link members, one name for two different contents or paths that leave the
  extraction folder (:func:`archive_problems`); nothing is decompressed to find out, the
  sizes are read from the central directory, and extraction never writes more than those
  declared sizes (:mod:`zipfile` stops at a member's declared size and checks its CRC);
* **modelDescriptions** that are well-formed XML but semantically wrong
  (:func:`semantic_problems`): duplicate value references, causality / variability /
  initial combinations the FMI standard forbids (FMI 2.0.4 section 2.2.7, FMI 3.0
  section 2.4.7.4), a missing or forbidden start value, a ``derivative`` or a
  ModelStructure entry pointing at no variable, and start values that are not numbers
  of the variable's type. ``fmpy validate`` finds several of these too; these checks run
  first, on the raw XML, so that none of them can crash a parser further on.
"""
from __future__ import annotations

import stat
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import PurePosixPath

__all__ = ["ArchiveLimits", "archive_problems", "semantic_problems", "LEGAL_COMBINATIONS"]


@dataclass(frozen=True)
class ArchiveLimits:
    """What an FMU archive may hold before it is refused unopened."""

    max_total_bytes: int = 2 * 1024 ** 3        #: sum of the members' uncompressed sizes
    max_members: int = 20_000                   #: number of members
    max_description_bytes: int = 64 * 1024 ** 2  #: modelDescription.xml alone


DEFAULT_LIMITS = ArchiveLimits()


def archive_problems(zf: zipfile.ZipFile, limits: ArchiveLimits = DEFAULT_LIMITS,
                     archive_bytes: int | None = None) -> list[str]:
    """What makes this archive unsafe to extract (empty when it is safe).

    ``archive_bytes`` (the archive's size on disk) only makes the message more telling.
    """
    out: list[str] = []
    infos = zf.infolist()
    if len(infos) > limits.max_members:
        out.append(f"{len(infos)} members (the limit is {limits.max_members})")
    total = 0
    seen: dict = {}
    for info in infos:
        name = info.filename
        total += info.file_size
        parts = PurePosixPath(name.replace("\\", "/")).parts
        if name.startswith(("/", "\\")) or (parts and ":" in parts[0]) or ".." in parts:
            out.append(f"member {name!r} would land outside the extraction folder (absolute path or '..')")
        mode = info.external_attr >> 16
        if info.create_system == 3 and stat.S_IFMT(mode) and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            kind = "a symbolic link" if stat.S_ISLNK(mode) else "not a regular file or folder"
            out.append(f"member {name!r} is {kind}")
        if name in seen and seen[name] != (info.CRC, info.file_size):   # identical copies are harmless
            out.append(f"member {name!r} appears twice, with different contents")
        seen.setdefault(name, (info.CRC, info.file_size))
        if name == "modelDescription.xml" and info.file_size > limits.max_description_bytes:
            out.append(f"modelDescription.xml expands to {info.file_size:,} bytes "
                       f"(the limit is {limits.max_description_bytes:,})")
    if total > limits.max_total_bytes:
        src = f" from an archive of {archive_bytes:,} bytes" if archive_bytes is not None else ""
        out.append(f"members expand to {total:,} bytes{src} (the limit is {limits.max_total_bytes:,}: a zip bomb?)")
    return out


# --------------------------------------------------------------------------------------
# the modelDescription
# --------------------------------------------------------------------------------------
#: (causality, variability) -> the initial values allowed and the default (FMI 2.0.4 table
#: in 2.2.7; FMI 3.0 2.4.7.4, which adds structuralParameter). ``None``: no initial at all.
LEGAL_COMBINATIONS: dict[tuple[str, str], tuple[tuple[str | None, ...], str | None]] = {
    ("structuralParameter", "fixed"): (("exact",), "exact"),
    ("structuralParameter", "tunable"): (("exact",), "exact"),
    ("parameter", "fixed"): (("exact",), "exact"),
    ("parameter", "tunable"): (("exact",), "exact"),
    ("calculatedParameter", "fixed"): (("calculated", "approx"), "calculated"),
    ("calculatedParameter", "tunable"): (("calculated", "approx"), "calculated"),
    ("input", "discrete"): ((None, "exact"), None),
    ("input", "continuous"): ((None, "exact"), None),
    ("output", "constant"): (("exact",), "exact"),
    ("output", "discrete"): (("calculated", "exact", "approx"), "calculated"),
    ("output", "continuous"): (("calculated", "exact", "approx"), "calculated"),
    ("local", "constant"): (("exact",), "exact"),
    ("local", "fixed"): (("calculated", "approx"), "calculated"),
    ("local", "tunable"): (("calculated", "approx"), "calculated"),
    ("local", "discrete"): (("calculated", "exact", "approx"), "calculated"),
    ("local", "continuous"): (("calculated", "exact", "approx"), "calculated"),
    ("independent", "continuous"): ((None,), None),
}

_FMI2_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
_FLOATS = ("Real", "Float32", "Float64")
_INTS = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")


@dataclass(frozen=True)
class _Var:
    name: str
    vr: str
    type: str
    causality: str
    variability: str
    initial: str | None
    start: str | None
    derivative: str | None
    line: str


def _variables(root: ET.Element, fmi3: bool) -> list[_Var]:
    mv = root.find("ModelVariables")
    out: list[_Var] = []
    if mv is None:
        return out
    for el in mv:
        attrs: dict[str, str | None]
        if fmi3:
            typ, attrs = el.tag, dict(el.attrib)
            start = attrs.get("start")
            if start is None and el.find("Start") is not None:       # String / Binary starts
                start = " ".join(s.get("value", "") for s in el.findall("Start"))
        else:
            if el.tag != "ScalarVariable":
                continue
            kids = [k for k in el if k.tag in _FMI2_TYPES]
            typ = kids[0].tag if kids else "?"
            attrs = dict(el.attrib)
            start = kids[0].get("start") if kids else None
            attrs["derivative"] = kids[0].get("derivative") if kids else None
        default_var = "continuous" if typ in _FLOATS else "discrete"
        out.append(_Var(attrs.get("name") or "?", attrs.get("valueReference") or "?", typ,
                        attrs.get("causality") or "local", attrs.get("variability") or default_var,
                        attrs.get("initial"), start, attrs.get("derivative"), f"#{len(out) + 1}"))
    return out


def _number_problem(v: _Var, fmi3: bool) -> str | None:
    if v.start is None or v.type in ("String", "Binary", "Clock", "?"):
        return None
    tokens = v.start.split() if fmi3 else [v.start.strip()]
    if not tokens:
        return f"variable {v.name!r} has an empty start value"
    for tok in tokens:
        try:
            if v.type in _FLOATS:
                float(tok)
            elif v.type in _INTS:
                int(tok)
            elif v.type == "Boolean" and tok not in ("true", "false", "1", "0"):
                raise ValueError
        except ValueError:
            return f"variable {v.name!r} of type {v.type} has start={v.start!r}, which is not a {v.type} value"
    return None


def semantic_problems(xml: bytes | str) -> list[str]:
    """What the FMI standard forbids in this (well-formed) modelDescription, one line each.

    Raises :class:`xml.etree.ElementTree.ParseError` when it is not well-formed XML.
    """
    root = ET.fromstring(xml)
    fmi3 = str(root.get("fmiVersion", "")).startswith("3")
    vs = _variables(root, fmi3)
    out: list[str] = []
    # value references: unique in FMI 3 (§2.4.7: aliases are <Alias> elements of one variable); in
    # FMI 2 (§2.2.7) variables of one base type sharing a value reference are an alias set, and may
    # differ in causality and variability (an output may alias a local or a state derivative); the
    # text forbids only a second start value: "At most one variable of the same alias set of
    # variables with variability != "constant" can have a start attribute."
    first: dict[tuple[str, str], _Var] = {}
    started: dict[tuple[str, str], _Var] = {}
    for v in vs:
        group = "all" if fmi3 else ("Integer" if v.type == "Enumeration" else v.type)
        key = (group, v.vr)
        p = first.get(key)
        if p is None:
            first[key] = v
        elif fmi3:
            out.append(f"variable {v.name!r} has the same value reference {v.vr} as variable {p.name!r} "
                       f"(FMI 3.0 §2.4.7: value references are unique; an alias is an <Alias> element)")
            continue
        if fmi3 or v.start is None or v.variability == "constant":
            continue
        s = started.get(key)
        if s is None:
            started[key] = v
        else:
            out.append(f"variable {v.name!r} has the same value reference {v.vr} as variable {s.name!r} and both "
                       f"have a start value (FMI 2.0 §2.2.7: at most one variable of an alias set with "
                       f"variability other than constant can have a start attribute)")
    for v in vs:
        combo = LEGAL_COMBINATIONS.get((v.causality, v.variability))
        if combo is None:
            out.append(f"variable {v.name!r}: the combination causality={v.causality!r} and "
                       f"variability={v.variability!r} is not allowed")
            continue
        allowed, default = combo
        if v.initial not in allowed and not (v.initial is None and default is not None):
            out.append(f"variable {v.name!r}: initial={v.initial!r} is not allowed with causality={v.causality!r} "
                       f"and variability={v.variability!r} (allowed: {', '.join(str(a) for a in allowed)})")
            continue
        initial = v.initial or default
        if v.type == "Clock":
            continue
        if (initial in ("exact", "approx") or v.causality == "input") and v.start is None:
            out.append(f"variable {v.name!r} (causality={v.causality!r}, initial={initial!r}) has no start value")
        if (initial == "calculated" or v.causality == "independent") and v.start is not None:
            out.append(f"variable {v.name!r} (causality={v.causality!r}, initial={initial!r}) must not have a "
                       f"start value")
        bad = _number_problem(v, fmi3)
        if bad:
            out.append(bad)
    # derivatives and the model structure
    by_vr = {v.vr: v for v in vs}
    for v in vs:
        if v.derivative is None:
            continue
        if fmi3:
            target = by_vr.get(v.derivative)
        else:
            try:
                k = int(v.derivative)
            except ValueError:
                k = 0
            target = vs[k - 1] if 1 <= k <= len(vs) else None
        if target is None:
            out.append(f"variable {v.name!r} has derivative={v.derivative!r}, which points at no variable")
        elif target.type not in _FLOATS:
            out.append(f"variable {v.name!r} is the derivative of {target.name!r}, which is of type {target.type}")
    ms = root.find("ModelStructure")
    if ms is not None:
        for el in ms:
            if fmi3:
                ref = el.get("valueReference")
                if ref is not None and ref not in by_vr:
                    out.append(f"ModelStructure/{el.tag} names value reference {ref}, which no variable has")
                elif ref is not None and el.tag == "ContinuousStateDerivative" and by_vr[ref].derivative is None:
                    out.append(f"ModelStructure/ContinuousStateDerivative names variable {by_vr[ref].name!r}, "
                               f"which has no derivative attribute")
            else:
                for unknown in el.findall("Unknown"):
                    try:
                        k = int(unknown.get("index", "0"))
                    except ValueError:
                        k = 0
                    if not 1 <= k <= len(vs):
                        out.append(f"ModelStructure/{el.tag}: an Unknown has index={unknown.get('index')!r}, which "
                                   f"points at no variable (there are {len(vs)})")
                    elif el.tag == "Derivatives" and vs[k - 1].derivative is None:
                        out.append(f"ModelStructure/Derivatives names variable {vs[k - 1].name!r}, which has no "
                                   f"derivative attribute")
    return out

"""The bench's one JUnit writer (the Surefire/Ant format CI servers read): single studies and
Monte-Carlo studies alike give a list of :class:`Suite` to :func:`write_junit`."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Case", "Suite", "write_junit"]

#: characters XML 1.0 does not allow (a failure message may quote anything an FMU logged)
_ILLEGAL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def _text(s: object) -> str:
    return _ILLEGAL.sub("\ufffd", str(s))


@dataclass(frozen=True)
class Case:
    """One testcase: a check of a run (or one signal of the regression check)."""

    classname: str
    name: str
    time: float = 0.0
    properties: dict[str, str] = field(default_factory=dict)
    failure: str | None = None           #: the failure message; None: the case passed
    failure_type: str = "VerificationFailure"
    skipped: str | None = None           #: why the case could not decide (an inconclusive check)


@dataclass(frozen=True)
class Suite:
    """One testsuite: the cases of a run (a single study) or of a whole Monte-Carlo study."""

    name: str
    cases: tuple[Case, ...]
    time: float = 0.0
    properties: dict[str, str] = field(default_factory=dict)

    @property
    def failures(self) -> int:
        return sum(c.failure is not None for c in self.cases)

    @property
    def skipped(self) -> int:
        return sum(c.skipped is not None and c.failure is None for c in self.cases)


def write_junit(path: Path, name: str, suites: list[Suite]) -> None:
    """Write ``suites`` as one ``<testsuites>`` document at ``path``."""
    root = ET.Element("testsuites", name=_text(name), tests=str(sum(len(s.cases) for s in suites)),
                      failures=str(sum(s.failures for s in suites)), errors="0",
                      skipped=str(sum(s.skipped for s in suites)))
    for s in suites:
        el = ET.SubElement(root, "testsuite", name=_text(s.name), tests=str(len(s.cases)), failures=str(s.failures),
                           errors="0", skipped=str(s.skipped), time=f"{s.time:.3f}")
        if s.properties:
            props = ET.SubElement(el, "properties")
            for k, v in s.properties.items():
                ET.SubElement(props, "property", name=k, value=_text(v))
        for c in s.cases:
            tc = ET.SubElement(el, "testcase", classname=_text(c.classname), name=_text(c.name), time=f"{c.time:.3f}")
            if c.properties:
                props = ET.SubElement(tc, "properties")
                for k, v in c.properties.items():
                    ET.SubElement(props, "property", name=k, value=_text(v))
            if c.failure is not None:
                f = ET.SubElement(tc, "failure", message=_text(c.failure)[:500], type=c.failure_type)
                f.text = _text(c.failure)
            elif c.skipped is not None:
                ET.SubElement(tc, "skipped", message=_text(c.skipped)[:500]).text = _text(c.skipped)
    ET.indent(root)
    Path(path).write_bytes(ET.tostring(root, encoding="UTF-8", xml_declaration=True))

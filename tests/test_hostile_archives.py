"""Hostile FMU archives (zip bombs, too many members, links) and modelDescriptions that are
well-formed but semantically wrong: each refused by name before anything is extracted."""
from __future__ import annotations

import stat
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from harness.base.errors import FMUError
from harness.fmi.fmu import FMU
from harness.fmi.mdcheck import LEGAL_COMBINATIONS, ArchiveLimits, semantic_problems

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference-fmus"


def _members(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _bench_dirs() -> set[str]:
    return {p.name for p in Path(tempfile.gettempdir()).glob("bench-fmu-*")}


# ---- archives ---------------------------------------------------------------------------
def test_zip_bomb_is_refused_before_extraction(handwriting_fmus, tmp_path):
    """25 central-directory entries share one 100 MB member of zeros (overlapping members):
    2.6 GB declared from about 100 kB on disk, over the default 2 GiB limit."""
    bomb = tmp_path / "bomb.fmu"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in _members(handwriting_fmus[2]).items():
            zf.writestr(name, data)
        info = zipfile.ZipInfo("resources/zeros-00.bin")
        info.compress_type = zipfile.ZIP_DEFLATED
        with zf.open(info, "w") as f:
            block = bytes(1 << 20)
            for _ in range(100):
                f.write(block)
        real = zf.getinfo("resources/zeros-00.bin")
        for k in range(1, 25):                        # more names for the same compressed bytes
            dup = zipfile.ZipInfo(f"resources/zeros-{k:02d}.bin", real.date_time)
            for attr in ("compress_type", "compress_size", "file_size", "CRC", "header_offset", "flag_bits",
                         "external_attr", "create_system", "extract_version", "create_version"):
                setattr(dup, attr, getattr(real, attr))
            zf.filelist.append(dup)
    assert bomb.stat().st_size < 500_000
    before = _bench_dirs()
    with pytest.raises(FMUError) as info:
        FMU(bomb)
    msg = str(info.value)
    assert str(bomb) in msg and "zip bomb" in msg and "expand to 2,62" in msg, msg
    assert _bench_dirs() == before                       # nothing extracted, no folder made


def test_archive_over_a_lower_limit_is_refused(handwriting_fmus, tmp_path):
    members = _members(handwriting_fmus[2])
    members["resources/table.bin"] = bytes(3_000_000)
    fmu = _write(tmp_path / "big.fmu", members)
    FMU(fmu).close()                                      # fine under the default limit
    with pytest.raises(FMUError, match="expand to 3,"):
        FMU(fmu, limits=ArchiveLimits(max_total_bytes=2_000_000))


def test_too_many_members_is_refused(handwriting_fmus, tmp_path):
    members = _members(handwriting_fmus[2])
    members.update({f"resources/m{k}.txt": b"" for k in range(20_001)})
    with pytest.raises(FMUError, match=r"20,00\d members|200\d\d members"):
        FMU(_write(tmp_path / "many.fmu", members))


@pytest.mark.parametrize("mode, words", [(stat.S_IFLNK | 0o777, "symbolic link"),
                                         (stat.S_IFIFO | 0o644, "not a regular")])
def test_link_and_special_members_are_refused(handwriting_fmus, tmp_path, mode, words):
    path = _write(tmp_path / "link.fmu", _members(handwriting_fmus[2]))
    with zipfile.ZipFile(path, "a") as zf:
        info = zipfile.ZipInfo("resources/passwd")
        info.create_system = 3
        info.external_attr = mode << 16
        zf.writestr(info, "/etc/passwd")
    before = _bench_dirs()
    with pytest.raises(FMUError) as info:
        FMU(path)
    assert "resources/passwd" in str(info.value) and words in str(info.value)
    assert _bench_dirs() == before


def test_duplicate_member_is_refused(handwriting_fmus, tmp_path):
    path = _write(tmp_path / "dup.fmu", _members(handwriting_fmus[2]))
    with zipfile.ZipFile(path, "a") as zf, pytest.warns(UserWarning):
        zf.writestr("modelDescription.xml", b"<fmiModelDescription fmiVersion='2.0'/>")
    with pytest.raises(FMUError, match="'modelDescription.xml' appears twice, with different contents"):
        FMU(path)


# ---- modelDescription variants ----------------------------------------------------------
def _bases(handwriting_fmus) -> list[Path]:
    return [handwriting_fmus[2], handwriting_fmus[3], REFERENCE / "fmi2" / "BouncingBall.fmu",
            REFERENCE / "fmi3" / "Feedthrough.fmu", REFERENCE / "fmi3" / "StateSpace.fmu",
            REFERENCE / "fmi2" / "Feedthrough.fmu"]


class _MD:
    """A modelDescription as an element tree, with each variable's attribute holder."""

    def __init__(self, xml: bytes):
        self.root = ET.fromstring(xml)
        self.fmi3 = self.root.get("fmiVersion", "").startswith("3")
        mv = self.root.find("ModelVariables")
        self.vars = [el for el in mv if self.fmi3 or el.tag == "ScalarVariable"]

    def type_of(self, v) -> str:
        return v.tag if self.fmi3 else next(k.tag for k in v if k.tag in ("Real", "Integer", "Boolean", "String",
                                                                        "Enumeration"))

    def holder(self, v):            # where start and derivative live
        return v if self.fmi3 else next(k for k in v if k.tag == self.type_of(v))

    def combo(self, v) -> tuple[str, str]:
        floats = self.type_of(v) in ("Real", "Float32", "Float64")
        return v.get("causality", "local"), v.get("variability", "continuous" if floats else "discrete")

    def group(self, v) -> str:
        t = self.type_of(v)
        return "all" if self.fmi3 else ("Integer" if t == "Enumeration" else t)

    def bytes(self) -> bytes:
        return ET.tostring(self.root, encoding="utf-8", xml_declaration=True)


_FORBIDDEN = [("parameter", "continuous"), ("parameter", "discrete"), ("input", "fixed"), ("input", "constant"),
              ("output", "fixed"), ("output", "tunable"), ("independent", "discrete"),
              ("calculatedParameter", "constant"), ("independent", "fixed"), ("calculatedParameter", "continuous")]
_NOT_NUMBERS = st.sampled_from(["abc", "1.0.0", "1e", "0x1G", "--1", "1,5", "true!", "one"]) | \
    st.text(alphabet="abcdefghijklmopqrsuvwxyz_", min_size=1, max_size=6).filter(lambda s: s not in ("inf", "nan"))
_KINDS = ("duplicate_vr", "combination", "initial", "derivative", "start")


def _mutate(md: _MD, kind: str, data) -> tuple[str, str]:
    """Apply one semantic fault; return (the variable it names, a phrase the refusal must hold)."""
    vs = md.vars
    if kind == "duplicate_vr":
        if md.fmi3:              # FMI 3.0 §2.4.7: value references are unique
            pool, phrase = vs, "same value reference"
        else:                    # FMI 2.0 §2.2.7: an alias set has at most one (non-constant) start value
            pool = [v for v in vs if md.holder(v).get("start") is not None and md.combo(v)[1] != "constant"]
            phrase = "both have a start value"
        pairs = [(a, b) for a in pool for b in pool if a is not b and md.group(a) == md.group(b)]
        assume(pairs)
        a, b = data.draw(st.sampled_from(pairs))
        b.set("valueReference", a.get("valueReference"))
        later = b if vs.index(b) > vs.index(a) else a
        return later.get("name"), phrase
    if kind == "combination":
        v = data.draw(st.sampled_from(vs))
        c, var = data.draw(st.sampled_from(_FORBIDDEN))
        v.set("causality", c)
        v.set("variability", var)
        return v.get("name"), "is not allowed"
    if kind == "initial":
        options = [(v, i) for v in vs if md.combo(v) in LEGAL_COMBINATIONS
                   for i in ("exact", "approx", "calculated") if i not in LEGAL_COMBINATIONS[md.combo(v)][0]]
        assume(options)
        v, i = data.draw(st.sampled_from(options))
        v.set("initial", i)
        return v.get("name"), f"initial={i!r} is not allowed"
    if kind == "derivative":
        floats = [v for v in vs if md.type_of(v) in ("Real", "Float32", "Float64")]
        v = data.draw(st.sampled_from(floats))
        if md.fmi3:
            bad = str(max(int(x.get("valueReference")) for x in vs) + data.draw(st.integers(1, 1000)))
        else:
            bad = str(data.draw(st.sampled_from([0, -1, len(vs) + 1, len(vs) + 50])))
        md.holder(v).set("derivative", bad)
        return v.get("name"), "points at no variable"
    numeric = [v for v in vs if md.type_of(v) not in ("String", "Binary", "Clock")]
    v = data.draw(st.sampled_from(numeric))
    text = data.draw(_NOT_NUMBERS)
    if md.type_of(v) == "Boolean":
        assume(text not in ("true", "false", "1", "0"))
    md.holder(v).set("start", text)
    return v.get("name"), "not a"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(base=st.integers(0, 5), kind=st.sampled_from(_KINDS), data=st.data())
def test_semantically_wrong_model_description_is_refused_by_name(handwriting_fmus, tmp_path, base, kind, data):
    src = _bases(handwriting_fmus)[base]
    members = _members(src)
    md = _MD(members["modelDescription.xml"])
    name, phrase = _mutate(md, kind, data)
    members["modelDescription.xml"] = md.bytes()
    path = _write(tmp_path / f"{kind}.fmu", members)
    before = _bench_dirs()
    with pytest.raises(FMUError) as info:
        FMU(path)
    msg = str(info.value)
    assert "invalid modelDescription.xml" in msg and phrase in msg and repr(name) in msg, (kind, name, msg)
    assert _bench_dirs() == before


def test_the_unchanged_bases_pass(handwriting_fmus):
    """The control: every base of the variants above opens, and the checks find nothing."""
    for src in _bases(handwriting_fmus):
        assert semantic_problems(_members(src)["modelDescription.xml"]) == []
        FMU(src).close()


def test_an_fmi2_output_that_aliases_a_local_or_a_derivative_is_accepted(handwriting_fmus, tmp_path):
    """FMI 2.0 §2.2.7 lets variables sharing a value reference differ in causality and variability
    (FMPy's validate_fmu agrees); what it forbids is a second start value in the set (above)."""
    from fmpy.validation import validate_fmu

    members = _members(handwriting_fmus[2])
    md = _MD(members["modelDescription.xml"])
    reals = [v for v in md.vars if md.type_of(v) == "Real"]
    out = next(v for v in reals if v.get("causality") == "output" and md.holder(v).get("start") is None)
    local = next(v for v in reals if v.get("causality", "local") == "local" and v is not out)
    der = next(v for v in reals if md.holder(v).get("derivative") is not None)
    out.set("valueReference", local.get("valueReference"))          # an output aliasing a local
    out2 = next(v for v in reals if v.get("causality") == "output" and v is not out
                and md.holder(v).get("start") is None)
    out2.set("valueReference", der.get("valueReference"))           # ... and one aliasing a derivative
    members["modelDescription.xml"] = md.bytes()
    path = _write(tmp_path / "aliases.fmu", members)
    assert semantic_problems(members["modelDescription.xml"]) == []
    assert validate_fmu(str(path)) == []
    with FMU(path) as f:
        assert f.variables[out.get("name")].value_reference == f.variables[local.get("name")].value_reference

"""FMI cross-check artefacts: reference results next to the FMUs, and a command that checks them.

Layout (the FMI Cross-Check rules)::

    <root>/<FMI version>/<cs|me>/<platform>/<tool>/<tool version>/<Model>/
        <Model>.fmu       the FMU
        <Model>_in.csv    the input table (time, then one column per input; linear between rows)
        <Model>_ref.csv   the reference result (time, then the compared variables)
        <Model>_ref.opt   StartTime, StopTime, StepSize, RelTol
        ReadMe.md         what the run is and where the reference comes from

``python -m harness build`` writes one folder per plant, FMI version and interface under
``fmus/cross-check/``, with the reference computed by the system's independent numpy model
(never by the FMU). :func:`check_tree` (``python -m harness crosscheck DIR``) simulates every
FMU it finds with such files, ours or another tool's, and compares each reference column
within a tolerance tube (:mod:`harness.fmi.compare`).
"""
from __future__ import annotations

import csv
import json
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness._version import __version__
from harness.base.atomic import replace_file
from harness.base.errors import BenchError
from harness.fmi.compare import RULES_BAND, SignalComparison, Tolerance, compare_table
from harness.fmi.fmu import FMU
from harness.fmi.simulation import read_input_csv, simulate_fmu

log = logging.getLogger(__name__)

__all__ = ["CrossCheckCase", "CrossCheckResult", "Reference", "VERDICTS", "write_case", "write_system_cases",
           "check_case", "check_tree", "read_opt", "TOOL"]

TOOL = "manifold-bench"
PLATFORM = {2: "linux64", 3: "x86_64-linux"}


class CrossCheckError(BenchError):
    """A cross-check folder that cannot be read."""


@dataclass(frozen=True)
class CrossCheckCase:
    """A driven open-loop run of a plant with its independent reference result."""

    model: str
    description: str
    inputs: dict                       #: "time" and one array per input
    reference: dict                    #: "time" and one array per compared variable
    start_time: float
    stop_time: float
    step: float
    rel_tol: float
    start_values: dict = field(default_factory=dict)


def constant_inputs(names, values, start_time: float, stop_time: float) -> dict:
    """An ``_in.csv`` table that holds each input ``names[i]`` at ``values[i]`` over the run."""
    return {"time": np.array([start_time, stop_time]), **{n: np.array([v, v]) for n, v in zip(names, values)}}


#: a folder's verdicts: checked and inside the tubes, checked and outside, not checked (the folder
#: says why: ``.nofmu``), or not checkable (its files cannot be read)
VERDICTS = ("PASS", "FAIL", "SKIPPED", "ERROR")


@dataclass(frozen=True)
class CrossCheckResult:
    """One folder checked: its verdict (:data:`VERDICTS`) and why."""

    folder: Path
    model: str
    interface: str
    passed: bool
    signals: tuple[SignalComparison, ...]
    message: str = ""
    verdict: str = ""                   #: PASS, FAIL, SKIPPED or ERROR (default: PASS or FAIL by ``passed``)

    def __post_init__(self) -> None:
        if not self.verdict:
            object.__setattr__(self, "verdict", "PASS" if self.passed else "FAIL")
        if self.verdict not in VERDICTS or self.passed != (self.verdict == "PASS"):
            raise ValueError(f"verdict {self.verdict!r} with passed={self.passed}")

    @property
    def fails(self) -> bool:
        """A failure or an error: what makes ``crosscheck`` exit with 1."""
        return self.verdict in ("FAIL", "ERROR")

    def to_dict(self) -> dict:
        return {"folder": str(self.folder), "model": self.model, "interface": self.interface, "passed": self.passed,
                "verdict": self.verdict, "message": self.message, "signals": [s.to_dict() for s in self.signals]}


def _write_csv(path: Path, table: dict) -> None:
    names = list(table)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(np.asarray(table[n], float) for n in names)):
            w.writerow([repr(float(v)) for v in row])


@dataclass(frozen=True)
class Reference:
    """A reference table: its columns (an array cell ``"1 2 3"`` becomes columns ``v[1]``, ``v[2]``,
    ...), the half-unit of the last printed digit of its times, and the times given twice (an
    event: the values just before and just after it)."""

    columns: dict
    time_resolution: float = 0.0
    events: tuple[float, ...] = ()


def _resolution(text: str) -> float:
    """Half a unit of the last digit ``text`` prints (``"12.5664"``: 5e-5; ``"1e-3"``: 0)."""
    s = text.strip().lower()
    if "e" in s or "." not in s:
        return 0.0
    return 0.5 * 10.0 ** -len(s.split(".", 1)[1])


def _read_reference(path: Path) -> Reference:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CrossCheckError(f"{path}: cannot read the table: {exc}") from None
    if not rows or not rows[0] or rows[0][0].strip().strip('"') != "time":
        raise CrossCheckError(f"{path}: a cross-check table starts with a header line whose first column is 'time'")
    names = [h.strip().strip('"') for h in rows[0]]
    body = [r for r in rows[1:] if r]
    if not body:
        raise CrossCheckError(f"{path}: the table has a header and no rows")
    if any(len(r) != len(names) for r in body):
        bad = next(i for i, r in enumerate(rows[1:], 2) if r and len(r) != len(names))
        raise CrossCheckError(f"{path}: line {bad} has {len(rows[bad - 1])} values for {len(names)} columns")
    columns: dict = {}
    for j, name in enumerate(names):
        try:
            cells = [[float(x) for x in r[j].split()] for r in body]
        except ValueError as exc:
            raise CrossCheckError(f"{path}: column {name!r} is not numbers ({exc})") from None
        widths = {len(c) for c in cells}
        if widths == {1}:
            columns[name] = np.array([c[0] for c in cells])
        elif len(widths) == 1 and j > 0 and 0 not in widths:     # an FMI 3 array, one cell a row
            data = np.array(cells)
            for i in range(data.shape[1]):
                columns[f"{name}[{i + 1}]"] = data[:, i]
        else:
            raise CrossCheckError(f"{path}: column {name!r} has {sorted(widths)} values in its cells")
    t = columns["time"]
    if np.any(np.diff(t) < 0):
        raise CrossCheckError(f"{path}: the times decrease at line {int(np.argmax(np.diff(t) < 0)) + 3}")
    events = tuple(float(x) for x in np.unique(t[1:][np.diff(t) == 0]))
    return Reference(columns, max(_resolution(r[0]) for r in body), events)


def read_opt(path: Path) -> dict:
    """``<Model>_ref.opt``: ``Key, value`` lines (StartTime, StopTime, StepSize, RelTol)."""
    out = {}
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CrossCheckError(f"{path}: cannot read the experiment: {exc}") from None
    for line in text.splitlines():
        if not line.strip():
            continue
        k, _, v = line.partition(",")
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise CrossCheckError(f"{path}: bad line {line!r} (Key, number)") from None
    missing = {"StartTime", "StopTime", "StepSize", "RelTol"} - set(out)
    if missing:
        raise CrossCheckError(f"{path}: missing {', '.join(sorted(missing))}")
    return out


def write_case(case: CrossCheckCase, fmu_path: Path, folder: Path, interface: str, tool_line: str) -> Path:
    """One cross-check folder: the FMU and the four files."""
    folder.mkdir(parents=True, exist_ok=True)
    m = case.model
    shutil.copy(fmu_path, folder / f"{m}.fmu")
    _write_csv(folder / f"{m}_in.csv", case.inputs)
    _write_csv(folder / f"{m}_ref.csv", case.reference)
    (folder / f"{m}_ref.opt").write_text(f"StartTime, {case.start_time!r}\nStopTime, {case.stop_time!r}\n"
                                         f"StepSize, {case.step!r}\nRelTol, {case.rel_tol!r}\n")
    (folder / "ReadMe.md").write_text(
        f"# {m} ({interface})\n\n{case.description}\n\nExported by {tool_line}. The reference `{m}_ref.csv` "
        "comes from the bench's independent numpy/scipy model of the same equations (scipy's DOP853 at rtol 1e-11), "
        f"not from this FMU. Inputs: `{m}_in.csv` (linear between rows). Experiment: `{m}_ref.opt`.\n")
    return folder


def write_system_cases(systems, fmu_dir: Path, root: Path | None = None) -> list[Path]:
    """The cross-check folders of every system with a case, for its FMI 2 and 3 FMUs in ``fmu_dir``."""

    root = Path(root) if root else Path(fmu_dir) / "cross-check"
    out = []
    for sys_ in systems:
        if sys_.crosscheck is None:
            continue
        case = sys_.crosscheck()
        for v in (2, 3):
            fmu = Path(fmu_dir) / f"fmi{v}" / f"{case.model}.fmu"
            if not fmu.exists():
                continue
            for itf in ("cs", "me"):
                folder = root / f"{v}.0" / itf / PLATFORM[v] / TOOL / __version__ / case.model
                out.append(write_case(case, fmu, folder, itf.upper(), f"{TOOL} {__version__}"))
        log.info("wrote the cross-check folders of %s under %s", case.model, root)
    return out


def _interface(folder: Path) -> str:
    return "ME" if "me" in [p.lower() for p in folder.parts] else "CS"


def _columns(ref: dict, fmu: FMU) -> tuple[dict, list[str]]:
    """The reference's columns named as the result names them, and the variables to record.

    A column may be a variable (``q[1]`` in FMI 2 is one), an element of an FMI 3 array
    (``outputs[1]``; ``outputs[1,2]``), or an array written one cell a row (read as
    ``outputs[1]`` ... in C order, renamed to the array's indices)."""
    cols, record = {}, []
    for c, v in ref.items():
        if c == "time":
            continue
        base, _, idx = c.partition("[")
        var = fmu.variables.get(c) or fmu.variables.get(base)
        name = c
        if var is not None and var.name == base and len(var.shape) > 1 and "," not in idx and idx[:-1].isdigit():
            flat = int(idx[:-1]) - 1               # a flattened element of a matrix: its indices
            ix = np.unravel_index(flat, var.shape) if flat < int(np.prod(var.shape)) else None
            name = f"{base}[{','.join(str(i + 1) for i in ix)}]" if ix is not None else c
        cols[name] = v
        want = var.name if var is not None else c
        if want not in record:
            record.append(want)
    return cols, record


def check_case(folder: Path, tol: Tolerance = Tolerance(), criterion: str = "tube") -> CrossCheckResult:
    """Simulate the FMU of one cross-check folder and compare it with its reference.

    A folder with a ``.nofmu`` marker is SKIPPED; one whose files cannot be read raises
    :class:`CrossCheckError` (:func:`check_tree` makes it an ERROR). Times given twice in the
    reference (an event: the values before and after it) are compared on neither side: the
    result holds one value there. The reference's last time counts as reached within half a
    unit of its last printed digit. ``criterion``: the bench's tube ``tol`` (default) or the
    cross-check rules' band (``"rules"``, :func:`harness.fmi.compare.compare_band`)."""
    folder = Path(folder)
    if (folder / ".nofmu").exists():
        return CrossCheckResult(folder, folder.name, _interface(folder), False, (),
                                "the tool exports no FMU for this model here (.nofmu)", verdict="SKIPPED")
    refs = sorted(folder.glob("*_ref.csv"))
    if len(refs) != 1:
        raise CrossCheckError(f"{folder}: expected one <Model>_ref.csv, found {len(refs)}")
    model = refs[0].name[:-len("_ref.csv")]
    fmu = folder / f"{model}.fmu"
    if not fmu.exists():
        raise CrossCheckError(f"{folder}: no {model}.fmu next to {refs[0].name}")
    opt = read_opt(folder / f"{model}_ref.opt")
    interface = _interface(folder)
    ref = _read_reference(refs[0])

    with FMU(fmu) as f:
        if not f.supports(interface):
            interface = "CS" if f.supports("CS") else "ME"
        inp = folder / f"{model}_in.csv"
        inputs = read_input_csv(inp, f) if inp.exists() else None
        cols, record = _columns(ref.columns, f)
        try:
            res = simulate_fmu(f, interface, start_time=opt["StartTime"], stop_time=opt["StopTime"],
                               step=opt["StepSize"],          # 0: the FMU's own step (the rules' variable step)
                               inputs=inputs, outputs=record, tolerance=opt["RelTol"])
        except Exception as exc:       # a failing FMU is a failed check with its reason, not a crash
            return CrossCheckResult(folder, model, interface, False, (), f"simulation failed: {exc}")
    t_ref = ref.columns["time"]
    keep = ~np.isin(t_ref, ref.events)
    names = list(cols)
    cmp = compare_table(t_ref[keep], {n: cols[n][keep] for n in names}, res.t, res, names, tol,
                        time_resolution=ref.time_resolution, criterion=criterion)
    _write_csv(folder / f"{model}_out.csv", {"time": res.t, **{n: res[n] for n in names if n in res.columns}})
    ok = all(c.passed for c in cmp)
    ev = (f"; {len(ref.events)} event instant(s) in the reference compared on neither side" if ref.events else "")
    return CrossCheckResult(folder, model, interface, ok, tuple(cmp),
                            f"{sum(c.passed for c in cmp)}/{len(cmp)} signals inside the "
                            f"{'tube' if criterion == 'tube' else 'rules band'}{ev}")


def check_tree(root: Path, tol: Tolerance = Tolerance(), report: Path | None = None,
               criterion: str = "tube") -> list[CrossCheckResult]:
    """Every cross-check folder under ``root`` (those holding a ``*_ref.csv`` or a ``.nofmu``),
    each with a verdict: one that cannot be checked is an ERROR with its reason, and the others
    go on. The verdicts go to ``report/crosscheck.json`` and to each folder's ``passed`` or
    ``failed`` marker (FAIL and ERROR: ``failed``; SKIPPED: neither)."""
    root = Path(root)
    if not root.exists():
        raise CrossCheckError(f"{root}: no such folder")
    folders = sorted({p.parent for p in root.rglob("*_ref.csv")} | {p.parent for p in root.rglob(".nofmu")})
    if not folders:
        raise CrossCheckError(f"{root}: no cross-check folder (<Model>.fmu with <Model>_ref.csv and _ref.opt) found")
    results = []
    for folder in folders:
        try:
            results.append(check_case(folder, tol, criterion))
        except (CrossCheckError, BenchError, OSError, ValueError) as exc:
            msg = " ".join(str(exc).split())
            results.append(CrossCheckResult(folder, folder.name, _interface(folder), False, (), msg,
                                            verdict="ERROR"))
    if report is not None:
        with replace_file(Path(report) / "crosscheck.json", "write the cross-check verdicts") as tmp:
            tmp.write_text(json.dumps({"criterion": criterion,
                                       "tolerance": tol.__dict__ if criterion == "tube" else RULES_BAND,
                                       "passed": not any(r.fails for r in results),
                                       "counts": {v: sum(r.verdict == v for r in results) for v in VERDICTS},
                                       "cases": [r.to_dict() for r in results]}, indent=1, default=str))
    for r in results:        # the cross-check rules' marker files
        mark = {"PASS": "passed", "FAIL": "failed", "ERROR": "failed"}.get(r.verdict)
        for other in ("passed", "failed"):
            if other != mark and (r.folder / other).exists():
                (r.folder / other).unlink()
        if mark is not None:
            (r.folder / mark).write_text(r.message + "\n")
    return results

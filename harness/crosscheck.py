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
within a tolerance tube (:mod:`harness.compare`).
"""
from __future__ import annotations

import csv
import json
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .compare import SignalComparison, Tolerance, compare_table
from .errors import BenchError

log = logging.getLogger(__name__)

__all__ = ["CrossCheckCase", "CrossCheckResult", "write_case", "write_system_cases", "check_case", "check_tree",
           "read_opt", "TOOL"]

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


@dataclass(frozen=True)
class CrossCheckResult:
    """One folder checked."""

    folder: Path
    model: str
    interface: str
    passed: bool
    signals: tuple[SignalComparison, ...]
    message: str = ""

    def to_dict(self) -> dict:
        return {"folder": str(self.folder), "model": self.model, "interface": self.interface, "passed": self.passed,
                "message": self.message, "signals": [s.to_dict() for s in self.signals]}


def _write_csv(path: Path, table: dict) -> None:
    names = list(table)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(np.asarray(table[n], float) for n in names)):
            w.writerow([repr(float(v)) for v in row])


def _read_csv(path: Path) -> dict:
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
    try:
        data = np.array([[float(v) for v in r] for r in body], dtype=float)
    except ValueError as exc:
        raise CrossCheckError(f"{path}: not a table of numbers ({exc})") from None
    return {n: data[:, i] for i, n in enumerate(names)}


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

    from .build import __version__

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


def check_case(folder: Path, tol: Tolerance = Tolerance()) -> CrossCheckResult:
    """Simulate the FMU of one cross-check folder and compare it with its reference."""
    from .simulation import read_input_csv, simulate_fmu

    folder = Path(folder)
    refs = sorted(folder.glob("*_ref.csv"))
    if len(refs) != 1:
        raise CrossCheckError(f"{folder}: expected one <Model>_ref.csv, found {len(refs)}")
    model = refs[0].name[:-len("_ref.csv")]
    fmu = folder / f"{model}.fmu"
    if not fmu.exists():
        raise CrossCheckError(f"{folder}: no {model}.fmu next to {refs[0].name}")
    opt = read_opt(folder / f"{model}_ref.opt")
    interface = "ME" if "me" in [p.lower() for p in folder.parts] else "CS"
    ref = _read_csv(refs[0])
    from .fmu import FMU

    with FMU(fmu) as f:
        if not f.supports(interface):
            interface = "CS" if f.supports("CS") else "ME"
        inp = folder / f"{model}_in.csv"
        inputs = read_input_csv(inp, f) if inp.exists() else None
        names = [n for n in ref if n != "time"]
        try:
            res = simulate_fmu(f, interface, start_time=opt["StartTime"], stop_time=opt["StopTime"],
                               step=opt["StepSize"],
                               inputs=inputs, outputs=names, tolerance=opt["RelTol"])
        except Exception as exc:       # a failing FMU is a failed check with its reason, not a crash
            return CrossCheckResult(folder, model, interface, False, (), f"simulation failed: {exc}")
    cmp = compare_table(ref["time"], ref, res.t, res, names, tol)
    _write_csv(folder / f"{model}_out.csv", {"time": res.t, **{n: res[n] for n in names}})
    ok = all(c.passed for c in cmp)
    return CrossCheckResult(folder, model, interface, ok, tuple(cmp),
                            f"{sum(c.passed for c in cmp)}/{len(cmp)} signals inside the tube")


def check_tree(root: Path, tol: Tolerance = Tolerance(), report: Path | None = None) -> list[CrossCheckResult]:
    """Every cross-check folder under ``root`` (those holding a ``*_ref.csv``); verdicts to ``report``."""
    root = Path(root)
    if not root.exists():
        raise CrossCheckError(f"{root}: no such folder")
    folders = sorted({p.parent for p in root.rglob("*_ref.csv")})
    if not folders:
        raise CrossCheckError(f"{root}: no cross-check folder (<Model>.fmu with <Model>_ref.csv and _ref.opt) found")
    results = [check_case(f, tol) for f in folders]
    if report is not None:
        from .atomic import replace_file

        with replace_file(Path(report) / "crosscheck.json", "write the cross-check verdicts") as tmp:
            tmp.write_text(json.dumps({"tolerance": tol.__dict__, "passed": all(r.passed for r in results),
                                       "cases": [r.to_dict() for r in results]}, indent=1, default=str))
    for r in results:        # the cross-check rules' marker files
        (r.folder / ("passed" if r.passed else "failed")).write_text(r.message + "\n")
        other = r.folder / ("failed" if r.passed else "passed")
        if other.exists():
            other.unlink()
    return results

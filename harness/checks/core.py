"""What every check shares: :class:`CheckResult` and a run's outcome, the thresholds (shared
file and a system's own), the decision of a multi-criterion check, quadratures, the
balance tolerances, and :func:`run_checks`.
"""
from __future__ import annotations

import difflib
import math
import tomllib
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from harness.base.errors import ThresholdError
from harness.sim.cosim import RunResult
from harness.spec import registry as systems

if typing.TYPE_CHECKING:
    from harness.base.controller import Controller
    from harness.spec.scenario import ScenarioBase
    from harness.spec.system import System

    #: ``linearizer(scenario, controller, x)``: the closed loop linearised at ``x`` (Runner.linearize)
    Linearizer = Callable[[ScenarioBase, Controller, np.ndarray], Any]



__all__ = ["DEFAULTS_FILE", "read_thresholds", "default_thresholds", "thresholds_for", "OUTCOMES", "CheckResult",
           "outcome", "failed", "trapezoid", "settle_time", "damping_work", "run_completed", "DEFAULT_TOLERANCE",
           "balance_limit", "missing_outputs"]


DEFAULTS_FILE = Path(__file__).with_name("thresholds.toml")


def read_thresholds(path: str | Path) -> dict[str, float]:
    """A thresholds file (TOML, the names ``<check>.<quantity>``) as floats: the shared one,
    or a system's own next to its code."""
    return {k: float(v) for k, v in tomllib.loads(Path(path).read_text()).items()}


def default_thresholds(system: System | None = None) -> dict[str, float]:
    """The defaults: the generic checks' (``thresholds.toml``), the bench's own systems' (those
    under ``harness/systems/``, as when all were one file), and those of ``system`` (a
    :class:`~harness.spec.system.System`, e.g. a user's) last, in name order."""
    th = read_thresholds(DEFAULTS_FILE)
    for s in systems.registry().values():
        if s.scenario.__module__.startswith("harness.systems."):
            th.update({k: float(v) for k, v in s.thresholds.items()})
    if system is not None:
        th.update({k: float(v) for k, v in system.thresholds.items()})
    return dict(sorted(th.items()))      # in name order: the same whichever order the systems were found in


def thresholds_for(scenario: ScenarioBase | None = None, overrides: dict[str, float] | None = None) -> dict[str, float]:
    """Defaults (shared and the scenario's system's), then the scenario's table, then
    ``overrides``; unknown names are errors."""

    every = default_thresholds()
    for s in systems.registry().values():
        every.update({k: float(v) for k, v in s.thresholds.items()})
    th = default_thresholds(systems.of(scenario)) if scenario is not None else dict(every)
    for src, extra in (("scenario", scenario.thresholds if scenario else {}), ("override", overrides or {})):
        known = th if src == "scenario" else every
        unknown = sorted(set(extra) - set(known))
        if unknown:

            where = f"{scenario.source}: " if src == "scenario" and scenario is not None and scenario.source else ""
            close = list(dict.fromkeys(c for u in unknown                # best match first
                                       for c in difflib.get_close_matches(u, list(known), n=3, cutoff=0.5)))
            raise ThresholdError(f"{where}unknown threshold(s) {', '.join(unknown)} ({src})"
                                 + (f"; closest: {', '.join(close)}" if close else "")
                                 + f"; known: {', '.join(sorted(known))}")
        # an override of another system's threshold (a study of several systems) is not this run's
        th.update({k: float(v) for k, v in extra.items() if k in th})
    return th


#: the three outcomes of a check: the evidence decides for or against, or it cannot decide
OUTCOMES = ("pass", "fail", "inconclusive")


@dataclass(frozen=True)
class CheckResult:
    """Verdict of one check on one run: pass, fail or inconclusive, with its cause in ``message``.

    ``inconclusive`` means the evidence at hand cannot decide (a run too short to see it
    settle, a linearisation point that is not an equilibrium, a ratio of two quantities below
    their resolution); ``passed`` is then False. ``metric`` and ``threshold`` are those of the
    criterion that decided (``criterion`` names it when the check has several).
    """

    name: str
    passed: bool
    metric: float                 #: the measured value the verdict is based on
    threshold: float
    where: float | None = None    #: time [s] of the worst value, when it has one
    message: str = ""
    details: dict = field(default_factory=dict)
    inconclusive: bool = False    #: the evidence cannot decide; ``message`` says why
    criterion: str = ""           #: which of the check's criteria ``metric`` and ``threshold`` belong to

    def __post_init__(self) -> None:
        if self.passed and self.inconclusive:
            raise ValueError(f"check {self.name!r}: a verdict cannot be both pass and inconclusive")

    @property
    def verdict(self) -> str:
        """``"pass"``, ``"fail"`` or ``"inconclusive"``."""
        return "inconclusive" if self.inconclusive else "pass" if self.passed else "fail"

    @property
    def fails(self) -> bool:
        """The check found a violation (neither a pass nor inconclusive)."""
        return not self.passed and not self.inconclusive

    def to_dict(self) -> dict:
        return {"name": self.name, "verdict": self.verdict, "metric": _num(self.metric),
                "threshold": _num(self.threshold), "where": _num(self.where), "message": self.message,
                "criterion": self.criterion,
                "details": {k: (_num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                            for k, v in self.details.items()}}


def outcome(checks: Iterable[CheckResult]) -> str:
    """The outcome of a run from its checks: ``"fail"`` when any fails, else ``"inconclusive"``
    when any is, else ``"pass"``."""
    verdicts = {c.verdict for c in checks}
    return "fail" if "fail" in verdicts else "inconclusive" if "inconclusive" in verdicts else "pass"


def _num(v: Any) -> Any:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else str(v)


def failed(name: str, r: RunResult) -> CheckResult:
    """The verdict of a check that cannot be computed because the run failed."""
    return CheckResult(name, False, float("nan"), float("nan"), message=f"run failed: {r.reason}")


def trapezoid(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Cumulative trapezoidal integral of samples ``f`` over ``t``, starting at 0: what
    ``scipy.integrate.cumulative_trapezoid(f, t, axis=0, initial=0)`` computes, operation for
    operation (the same numbers; without importing scipy.integrate, 0.6 s in every worker)."""
    f = np.asarray(f, dtype=float)
    if len(f) == 0:
        return np.zeros(1)
    d = np.diff(np.asarray(t, dtype=float)).reshape((-1,) + (1,) * (f.ndim - 1))
    res = np.cumsum(d * (f[1:] + f[:-1]) / 2.0, axis=0)
    return np.concatenate((np.zeros((1,) + res.shape[1:]), res), axis=0)


def settle_time(t: np.ndarray, err: np.ndarray, frac: float) -> float:
    """Time after which ``err`` stays within ``frac`` of its initial value (inf: never)."""
    e0 = err[0] if err[0] > 0 else err.max()
    above = np.nonzero(err > frac * e0)[0]
    if above.size == 0:
        return 0.0
    if above[-1] == len(err) - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def damping_work(r: RunResult, qd: np.ndarray, c0: float | np.ndarray, signal: str = "W_c") -> np.ndarray:
    """D(t) = ∫q̇ᵀ(C + C0)q̇ dt: the controller's damping work (its signal ``signal``, integrated
    every communication step, see :class:`harness.base.controller.DampingWork`) plus the plant's
    diagonal joint damping ``c0`` integrated over the recorded samples."""
    wc = r[signal] if signal in r.signal_names else 0.0
    return wc + trapezoid(r.t, (qd ** 2 * np.asarray(c0)).sum(1))


def run_completed(r: RunResult, horizon: float) -> CheckResult:
    """The run reached the end of its horizon (no FMU error, no NaN, no bound left)."""
    end = float(r.t[-1]) if len(r.t) else 0.0
    return CheckResult("run", r.ok, end, horizon, where=end,
                       message="completed" if r.ok else f"stopped at t = {end:.4g} s: {r.reason}")


def _rise(V: np.ndarray) -> tuple[float, int, float]:
    """(L0, k, rise): the reference V(0) (or max |V| when V(0) ≤ 0), the sample of the largest
    rise V(t) − min_{s≤t} V(s), and that rise relative to L0."""
    L0 = float(V[0]) if V[0] > 0 else float(np.abs(V).max() or 1.0)
    rise = V - np.minimum.accumulate(V)
    k = int(np.argmax(rise))
    return L0, k, float(rise[k] / L0)


def _worst(resid: np.ndarray, scale: float) -> tuple[int, float]:
    """(j, |resid[j]| / scale) at the largest |residual|."""
    j = int(np.argmax(np.abs(resid)))
    return j, float(abs(resid[j]) / scale)


def _not_positive(t: np.ndarray, V: np.ndarray, sym: str) -> str:
    """Why ``V`` cannot be a Lyapunov function at the samples, or ``""``: a sample with V < 0
    (beyond round-off of its largest magnitude), or V(0) ≤ 0 although V changes over the run
    (a start away from V's minimum with V ≤ 0 there)."""
    scale = float(np.max(np.abs(V))) if len(V) else 0.0
    if scale == 0.0:
        return ""
    k = int(np.argmin(V))
    if V[k] < -1e-12 * scale:
        return f"{sym} is not positive definite: {sym} = {V[k]:.4g} J < 0 at t = {t[k]:.4g} s"
    if V[0] <= 0.0 and np.ptp(V) > 1e-12 * scale:
        return f"{sym} is not positive definite: {sym}(0) = {V[0]:.3g} J although the state is not at rest there"
    return ""


def _decide(name: str, crits: list[tuple[str, float, float, bool]], **kw: Any) -> CheckResult:
    """A check of several criteria ``(criterion, metric, threshold, ok)``: the first that fails
    decides and gives its own metric and threshold; when all hold, the first one."""
    bad = [c for c in crits if not c[3]]
    crit, metric, lim, _ = bad[0] if bad else crits[0]
    return CheckResult(name, not bad, float(metric), float(lim), criterion=crit, **kw)


def _scale(*terms: float | np.ndarray) -> float:
    """The largest magnitude among arrays (and numbers) ``terms``: what a balance is relative to."""
    return float(max((np.max(np.abs(np.asarray(x, dtype=float))) for x in terms), default=0.0))


def _variation(*terms: np.ndarray) -> float:
    """Σ of the total variations Σ|Δx| of the integrated terms of a balance: what its error grows
    with, since an integrator with relative tolerance ``tol`` keeps each step's error of each
    integral within about ``tol`` of that step's increment (plus the states' own)."""
    return float(sum(np.abs(np.diff(np.asarray(x, dtype=float))).sum() for x in terms if np.ndim(x) and len(x) > 1))


#: the integrator tolerance a balance is judged against when the scenario sets none (the plants' default)
DEFAULT_TOLERANCE = 1e-8


def balance_limit(th: dict, key: str, tolerance: float | None) -> float:
    """The largest residual a balance may have relative to its scale: ``th[key]`` (a factor)
    times the integrator's relative tolerance (the scenario's, else :data:`DEFAULT_TOLERANCE`)."""
    return float(th[key]) * float(tolerance or DEFAULT_TOLERANCE)


def missing_outputs(r: RunResult, names: Iterable[str], check: str,
                    consequence: str = "its energy cannot be accounted for") -> CheckResult | None:
    """A failed ``check`` naming the outputs the plant FMU lacks, or None when it has them all."""
    lack = [n for n in names if n not in r.names]
    if not lack:
        return None
    return CheckResult(check, False, float("nan"), float("nan"),
                       message=f"the plant FMU has no output {', '.join(lack)}: {consequence}")

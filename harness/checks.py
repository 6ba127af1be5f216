"""Verification checks of one run: each returns a typed :class:`CheckResult`.

Checks of the handwriting robot (Sections 2, 4, 5):

``lyapunov``      E of eq (8) non-increasing, and the identity of eq (7) as a residual.
``m1``            convergence to M1 (eq 10) at the end of the horizon, with settle times.
``constraint``    max |φ| over the run.
``contact``       λ stays positive (the pen can only push on the paper).
``nullspace``     share of joint motion in the null space of J = [J_x; J_φ] (eq 32, Fig 8).
``stability``     poles of the closed loop linearised at the final state (python-control).

Thresholds come from ``thresholds.toml`` next to this module, overridden by a scenario's
``[thresholds]`` and then by the command line.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .controller import QD, Q
from .cosim import RunResult
from .scenario import Scenario

DEFAULTS_FILE = Path(__file__).with_name("thresholds.toml")


def default_thresholds() -> dict[str, float]:
    return {k: float(v) for k, v in tomllib.loads(DEFAULTS_FILE.read_text()).items()}


def thresholds_for(scenario: Scenario | None = None, overrides: dict[str, float] | None = None) -> dict[str, float]:
    """Defaults, then the scenario's table, then ``overrides``; unknown names are errors."""
    th = default_thresholds()
    for src, extra in (("scenario", scenario.thresholds if scenario else {}), ("override", overrides or {})):
        unknown = sorted(set(extra) - set(th))
        if unknown:
            raise KeyError(f"unknown threshold(s) {', '.join(unknown)} ({src}); known: {', '.join(sorted(th))}")
        th.update({k: float(v) for k, v in extra.items()})
    return th


@dataclass(frozen=True)
class CheckResult:
    """Verdict of one check on one run."""

    name: str
    passed: bool
    metric: float                 #: the measured value the verdict is based on
    threshold: float
    where: float | None = None    #: time [s] of the worst value, when it has one
    message: str = ""
    details: dict = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        return "pass" if self.passed else "fail"

    def to_dict(self) -> dict:
        return {"name": self.name, "verdict": self.verdict, "metric": _num(self.metric),
                "threshold": _num(self.threshold), "where": _num(self.where), "message": self.message,
                "details": {k: (_num(v) if isinstance(v, (int, float)) else v) for k, v in self.details.items()}}


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else str(v)


def _failed_run(name: str, r: RunResult) -> CheckResult:
    return CheckResult(name, False, float("nan"), float("nan"), message=f"run failed: {r.reason}")


def joints(r: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """q and qd of a handwriting run, shape (len(t), 4) each."""
    return r.stack(Q), r.stack(QD)


def lyapunov(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    """E = ½ q̇ᵀHq̇ + ½ Δxᵀ K Δx (eq 8) non-increasing; identity of eq (7) as a residual."""
    g = s.gains()
    dx = r["x"] - g.x_d[0]
    dy = r["y"] - g.x_d[1]
    E = r["Ekin"] + 0.5 * g.k * (dx ** 2 + dy ** 2)                     # eq (8)
    E0 = float(E[0]) if E[0] > 0 else float(np.abs(E).max() or 1.0)
    rise = E - np.minimum.accumulate(E)
    k = int(np.argmax(rise))
    # eq (7): E(t) - E(0) + ∫ qd'(C0 + C1) qd dt = 0; C1 part integrated by the controller every step
    _, qd = joints(r)
    c0 = np.array([s.plant.get(f"C0_{i}", 0.0) for i in range(1, 5)])
    p0 = (qd ** 2 * c0).sum(1)
    w0 = np.concatenate([[0.0], np.cumsum(0.5 * (p0[1:] + p0[:-1]) * np.diff(r.t))])
    wc = r["W_c"] if "W_c" in r.signal_names else 0.0
    resid = E - E[0] + wc + w0
    j = int(np.argmax(np.abs(resid)))
    res_rel = float(abs(resid[j]) / E0)
    rise_rel = float(rise[k] / E0)
    ok = rise_rel <= th["lyapunov.max_rise_rel"] and res_rel <= th["lyapunov.identity_residual_rel"]
    return CheckResult("lyapunov", ok, rise_rel, th["lyapunov.max_rise_rel"], where=float(r.t[k]),
                       message=f"max rise of E {rise_rel:.3g} E(0), identity residual {res_rel:.3g} E(0)",
                       details={"E0": E0, "E_end": float(E[-1]), "identity_residual_rel": res_rel,
                                "identity_residual_where": float(r.t[j]),
                                "identity_threshold": th["lyapunov.identity_residual_rel"]})


def _settle(t, err, frac):
    e0 = err[0] if err[0] > 0 else err.max()
    above = np.nonzero(err > frac * e0)[0]
    if above.size == 0:
        return 0.0
    if above[-1] == len(err) - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def m1(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    """Convergence to M1 = {φ = 0, x = x_d, y = y_d, q̇ = 0} (eq 10), λ → λ_d."""
    g = s.gains()
    _, qd = joints(r)
    vals = {"x_err": abs(r["x"][-1] - g.x_d[0]), "y_err": abs(r["y"][-1] - g.x_d[1]),
            "phi": abs(r["z"][-1]), "phid": abs(r["phid"][-1]), "qd_norm": float(np.linalg.norm(qd[-1])),
            "lambda_err": abs(r["lambda"][-1] - g.lambda_d)}
    ratios = {k: float(v) / th[f"m1.{k}"] for k, v in vals.items()}
    worst = max(ratios, key=ratios.get)
    err = np.hypot(r["x"] - g.x_d[0], r["y"] - g.x_d[1])
    det = {k: float(v) for k, v in vals.items()}
    det.update({"settle_2pct_s": _settle(r.t, err, 0.02), "settle_5pct_s": _settle(r.t, err, 0.05),
                "worst": worst})
    bad = [k for k, v in ratios.items() if v > 1.0]
    msg = ("converged" if not bad else "not converged: " + ", ".join(f"{k} = {vals[k]:.3g} > {th['m1.' + k]:g}"
                                                                         for k in bad))
    return CheckResult("m1", not bad, float(vals[worst]), th[f"m1.{worst}"], where=float(r.t[-1]),
                       message=msg, details=det)


def constraint(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    z = np.abs(r["z"])
    k = int(np.argmax(z))
    return CheckResult("constraint", bool(z[k] <= th["constraint.max_phi"]), float(z[k]),
                       th["constraint.max_phi"], where=float(r.t[k]), message=f"max |phi| = {z[k]:.3g} m")


def contact(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    lam = r["lambda"]
    k = int(np.argmin(lam))
    lim = th["contact.min_lambda"]
    below = lam <= lim
    dt = np.diff(r.t, append=r.t[-1])
    t_below = float(dt[below].sum())
    ok = bool(lam[k] > lim)
    msg = (f"lambda stays above {lim:g} N (min {lam[k]:.4g} N)" if ok else
           f"lambda <= {lim:g} N for {t_below * 1e3:.3g} ms (min {lam[k]:.4g} N at t = {r.t[k]:.4g} s): "
           "the pen would lift off the paper")
    return CheckResult("contact", ok, float(lam[k]), lim, where=float(r.t[k]), message=msg,
                       details={"time_below_s": t_below, "first_below_s": float(r.t[np.argmax(below)]) if below.any() else None})


def nullspace(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    """∫‖(I − J⁺J) q̇‖dt / ∫‖q̇‖dt and range(‖Δq‖²)/range(‖q‖²) (eq 32, Fig 8)."""
    model = s.arm_model()
    q, qd = joints(r)
    N = model.nullspace_projector(q)
    vn = np.linalg.norm(np.einsum("nij,nj->ni", N, qd), axis=1)
    va = np.linalg.norm(qd, axis=1)
    trap = lambda f: float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r.t)))
    share = trap(vn) / trap(va) if trap(va) > 0 else 0.0
    dq = np.einsum("nij,nj->ni", N, q)
    nq, ndq = (q ** 2).sum(1), (dq ** 2).sum(1)
    ratio = float(np.ptp(ndq) / np.ptp(nq)) if np.ptp(nq) > 0 else 0.0
    ok = share <= th["nullspace.share_max"] and ratio <= th["nullspace.range_ratio_max"]
    return CheckResult("nullspace", bool(ok), share, th["nullspace.share_max"],
                       message=f"null-space share of joint motion {share:.3g}, range ratio {ratio:.3g}",
                       details={"range_ratio": ratio, "range_ratio_threshold": th["nullspace.range_ratio_max"],
                                "norm_q2_range": float(np.ptp(nq)), "norm_dq2_range": float(np.ptp(ndq))})


def stability(r: RunResult, s: Scenario, th: dict, linearizer) -> CheckResult:
    """Poles of the closed loop linearised at the final state; zero modes along M1 allowed.

    ``linearizer(scenario, controller, x)`` returns a :class:`~harness.linearize.Linearization`
    (e.g. :meth:`harness.study.Runner.linearize`, or an :class:`~harness.fmu.FMU`).
    """
    import control

    from .linearize import linearize

    from dataclasses import replace

    q, qd = joints(r)
    frozen = ""
    if "theta_hat[1]" in r.signal_names:      # adaptive law: linearise with the final estimate held
        th_end = tuple(float(r[f"theta_hat[{i}]"][-1]) for i in (1, 2, 3))
        s = replace(s, controller=replace(s.controller, theta_hat0=th_end))
        frozen = " (Θ̂ frozen at its final value)"
    x_end = np.r_[q[-1], qd[-1]]
    if callable(linearizer):
        lin = linearizer(s, s.make_controller(), x_end)
    else:
        lin = linearize(linearizer, s.make_controller(), x_end, s.start_values())
    sys_ = lin.state_space()
    poles = np.asarray(control.poles(sys_))
    wn, zeta, _ = control.damp(sys_, doprint=False)
    tol = th["stability.zero_mode_tol"]
    zero = np.abs(poles.real) <= tol
    unstable = poles.real > tol
    k = int(np.argmax(poles.real))
    order = np.argsort(poles.real)
    return CheckResult(
        "stability", not bool(unstable.any()), float(poles.real[k]), tol, where=float(r.t[-1]),
        message=(f"{int(zero.sum())} zero mode(s), slowest decaying pole {np.sort(poles.real[~zero])[-1]:.4g} 1/s"
                 if not unstable.any() else f"{int(unstable.sum())} unstable pole(s), max Re = {poles.real[k]:.4g}")
        + frozen,
        details={"poles": [[float(poles[i].real), float(poles[i].imag)] for i in order],
                 "damping_ratios": [float(zeta[i]) for i in np.argsort(np.real(control.poles(sys_)))],
                 "zero_modes": int(zero.sum())})


def run_completed(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    """The run reached the end of its horizon (no FMU error, no NaN, no bound left)."""
    end = float(r.t[-1]) if len(r.t) else 0.0
    return CheckResult("run", r.ok, end, s.horizon, where=end,
                       message="completed" if r.ok else f"stopped at t = {end:.4g} s: {r.reason}")


def handwriting_checks(r: RunResult, s: Scenario, th: dict, linearizer=None) -> list[CheckResult]:
    """All handwriting checks of one run.

    A run that stopped early is still checked on the samples it recorded (so that, say, a
    rising E shows up in ``lyapunov``), and fails ``run`` and ``m1`` with its reason.
    """
    out = [run_completed(r, s, th)]
    names = ["lyapunov", "m1", "constraint", "contact", "nullspace"] + (["stability"] if linearizer is not None else [])
    if len(r.t) < 2:
        return out + [_failed_run(n, r) for n in names]
    out += [lyapunov(r, s, th), constraint(r, s, th), contact(r, s, th), nullspace(r, s, th)]
    out.insert(2, m1(r, s, th) if r.ok else _failed_run("m1", r))
    if linearizer is not None:
        if not r.ok:
            out.append(_failed_run("stability", r))
        else:
            try:
                out.append(stability(r, s, th, linearizer))
            except Exception as exc:
                out.append(CheckResult("stability", False, float("nan"), th["stability.zero_mode_tol"],
                                       message=f"linearisation failed: {exc}"))
    return out

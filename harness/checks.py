"""Verification checks of one run: each returns a typed :class:`CheckResult`.

Checks of the handwriting robot (Sections 2, 4, 5):

``lyapunov``      E of eq (8) non-increasing, and the identity of eq (7) as a residual.
``m1``            convergence to M1 (eq 10) at the end of the horizon, with settle times.
``constraint``    max |φ| over the run.
``contact``       λ stays positive (the pen can only push on the paper).
``nullspace``     share of joint motion in the null space of J = [J_x; J_φ] (eq 32, Fig 8).
``stability``     poles of the closed loop linearised at the final state (python-control).

Checks of the finger and the pivoted object (Section 3):

``lyapunov``      V of eq (27) (eq 24) or V0 of eq (30) (eq 29) non-increasing, dV/dt = −q̇ᵀCq̇.
``posture``       eq (24): θ → θ_d, Y → 0, f → f_d, at rest, at the end of the horizon.
``rest``          eq (29): finger and object at rest at the end of the horizon.
``constraint``    max |Q|, |R| over the run.
``rolling``       the contact-point velocities of finger and object agree (no slip),
                  computed from the kinematics, independently of R.
``contact``       f stays positive (the finger only pushes); time and depth of lift-off.
``friction``      the friction coefficient the rolling contact needs, max |λ| / f.
``stability``     as above.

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
from .finger import QD3
from .scenario import FingerScenario, Scenario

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


def _trap(t, f) -> np.ndarray:
    """Cumulative trapezoidal integral of samples ``f`` over ``t``, starting at 0."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])


def _energy_check(r: RunResult, L: np.ndarray, qd: np.ndarray, c0: np.ndarray, label: str, sym: str, th: dict,
                  note: str = "", details: dict | None = None) -> CheckResult:
    """``L`` non-increasing, and its identity L(t) − L(0) + ∫q̇ᵀ(C + C0)q̇ dt = 0 as a residual.

    The C part is the controller's W_c signal (integrated every step), the C0 part the plant's
    joint damping integrated here; both relative to L(0).
    """
    L0 = float(L[0]) if L[0] > 0 else float(np.abs(L).max() or 1.0)
    rise = L - np.minimum.accumulate(L)
    k = int(np.argmax(rise))
    wc = r["W_c"] if "W_c" in r.signal_names else 0.0
    resid = L - L[0] + wc + _trap(r.t, (qd ** 2 * c0).sum(1))
    j = int(np.argmax(np.abs(resid)))
    res_rel, rise_rel = float(abs(resid[j]) / L0), float(rise[k] / L0)
    ok = rise_rel <= th["lyapunov.max_rise_rel"] and res_rel <= th["lyapunov.identity_residual_rel"]
    return CheckResult("lyapunov", ok, rise_rel, th["lyapunov.max_rise_rel"], where=float(r.t[k]),
                       message=f"max rise of {label} {rise_rel:.3g} {sym}(0), identity residual {res_rel:.3g} {sym}(0)"
                               + note,
                       details={f"{sym}0": L0, f"{sym}_end": float(L[-1]), **(details or {}),
                                "identity_residual_rel": res_rel, "identity_residual_where": float(r.t[j]),
                                "identity_threshold": th["lyapunov.identity_residual_rel"]})


def lyapunov(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    """E = ½ q̇ᵀHq̇ + ½ Δxᵀ K Δx (eq 8) non-increasing; identity of eq (7) as a residual."""
    g = s.gains()
    dx = r["x"] - g.x_d[0]
    dy = r["y"] - g.x_d[1]
    E = r["Ekin"] + 0.5 * g.k * (dx ** 2 + dy ** 2)                     # eq (8)
    # eq (7): E(t) - E(0) + ∫ qd'(C0 + C1) qd dt = 0
    c0 = np.array([s.plant.get(f"C0_{i}", 0.0) for i in range(1, 5)])
    return _energy_check(r, E, joints(r)[1], c0, "E", "E", th)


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
    out = _final(r, vals, "m1", th)
    err = np.hypot(r["x"] - g.x_d[0], r["y"] - g.x_d[1])
    out.details.update({"settle_2pct_s": _settle(r.t, err, 0.02), "settle_5pct_s": _settle(r.t, err, 0.05)})
    return out


def constraint(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    z = np.abs(r["z"])
    k = int(np.argmax(z))
    return CheckResult("constraint", bool(z[k] <= th["constraint.max_phi"]), float(z[k]),
                       th["constraint.max_phi"], where=float(r.t[k]), message=f"max |phi| = {z[k]:.3g} m")


def _lift_off(r: RunResult, force: np.ndarray, lim: float, sym: str, what: str) -> CheckResult:
    """A contact force that must stay above ``lim``: its minimum, and how long it was not."""
    k = int(np.argmin(force))
    below = force <= lim
    t_below = float(np.diff(r.t, append=r.t[-1])[below].sum())
    ok = bool(force[k] > lim)
    msg = (f"{sym} stays above {lim:g} N (min {force[k]:.4g} N)" if ok else
           f"{sym} <= {lim:g} N for {t_below * 1e3:.3g} ms (min {force[k]:.4g} N at t = {r.t[k]:.4g} s): {what}")
    return CheckResult("contact", ok, float(force[k]), lim, where=float(r.t[k]), message=msg,
                       details={"time_below_s": t_below,
                                "first_below_s": float(r.t[np.argmax(below)]) if below.any() else None})


def contact(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    return _lift_off(r, r["lambda"], th["contact.min_lambda"], "lambda", "the pen would lift off the paper")


def nullspace(r: RunResult, s: Scenario, th: dict) -> CheckResult:
    """∫‖(I − J⁺J) q̇‖dt / ∫‖q̇‖dt and range(‖Δq‖²)/range(‖q‖²) (eq 32, Fig 8)."""
    model = s.arm_model()
    q, qd = joints(r)
    N = model.nullspace_projector(q)
    vn = np.linalg.norm(np.einsum("nij,nj->ni", N, qd), axis=1)
    va = np.linalg.norm(qd, axis=1)
    trap = lambda f: float(_trap(r.t, f)[-1])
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
    """Poles of the closed loop linearised at the final state; zero modes (along M1, or the
    family of rest states of eq 29) allowed.

    ``linearizer(scenario, controller, x)`` returns a :class:`~harness.linearize.Linearization`
    (e.g. :meth:`harness.study.Runner.linearize`, or an :class:`~harness.fmu.FMU`).
    """
    import control

    from .linearize import linearize

    from dataclasses import replace

    frozen = ""
    if "theta_hat[1]" in r.signal_names:      # adaptive law: linearise with the final estimate held
        th_end = tuple(float(r[f"theta_hat[{i}]"][-1]) for i in (1, 2, 3))
        s = replace(s, controller=replace(s.controller, theta_hat0=th_end))
        frozen = " (Θ̂ frozen at its final value)"
    x_end = np.array([r[n][-1] for n in s.state_names()])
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
        out.append(_stability_or_failure(r, s, th, linearizer))
    return out


# --------------------------------------------------------------------------------------
# finger and pivoted object (Section 3)
# --------------------------------------------------------------------------------------
def finger_V(r: RunResult, s: FingerScenario) -> np.ndarray:
    """V = ½{q̇ᵀHq̇ + Iθ̇² + βlΔθ² + (f_d/r)Y²} (eq 27); with β = 0 it is V0 of eq (30)."""
    g, pm = s.gains(), s.plant_model()
    return (r["Ekin"] + 0.5 * g.beta * pm.l_obj * (r["theta"] - g.theta_d) ** 2
            + 0.5 * g.f_d / pm.r * r["Y"] ** 2)


def finger_lyapunov(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    """V (eq 27) or V0 (eq 30) non-increasing; identity V(t) − V(0) + ∫q̇ᵀ(C + C0)q̇ dt = 0."""
    name = "V0 (eq 30)" if s.gains().beta == 0 else "V (eq 27)"
    note = ("; V0 is not positive definite on M4 (no term in theta), so it shows the object stops, not where"
            if s.gains().beta == 0 else "")
    c0 = np.array([s.plant.get(f"C0_{i}", 0.0) for i in (1, 2, 3)])
    return _energy_check(r, finger_V(r, s), r.stack(QD3), c0, name, "V", th, note, {"function": name})


def _final(r: RunResult, vals: dict, check: str, th: dict) -> CheckResult:
    """Final values ``vals`` against the thresholds ``<check>.<name>``; the worst ratio decides."""
    ratios = {k: float(v) / th[f"{check}.{k}"] for k, v in vals.items()}
    worst = max(ratios, key=ratios.get)
    bad = [k for k, v in ratios.items() if v > 1.0]
    msg = ("converged" if not bad else "not converged: " + ", ".join(
        f"{k} = {vals[k]:.3g} > {th[check + '.' + k]:g}" for k in bad))
    return CheckResult(check, not bad, float(vals[worst]), th[f"{check}.{worst}"], where=float(r.t[-1]),
                       message=msg, details={**{k: float(v) for k, v in vals.items()}, "worst": worst})


def posture(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    """Eq (24): θ → θ_d, Y → 0, f → f_d and rest at the end of the horizon (LaSalle on M4)."""
    g = s.gains()
    qd = r.stack(QD3)
    vals = {"theta_err": abs(r["theta"][-1] - g.theta_d), "Y": abs(r["Y"][-1]), "f_err": abs(r["f"][-1] - g.f_d),
            "qd_norm": float(np.linalg.norm(qd[-1])), "thetad": abs(r["thetad"][-1])}
    out = _final(r, vals, "posture", th)
    err = np.abs(r["theta"] - g.theta_d)
    out.details.update({"theta_end": float(r["theta"][-1]), "settle_2pct_s": _settle(r.t, err, 0.02),
                        "settle_5pct_s": _settle(r.t, err, 0.05)})
    return out


def rest(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    """Eq (29): the finger and the object come to rest (wherever θ ends)."""
    qd = r.stack(QD3)
    out = _final(r, {"qd_norm": float(np.linalg.norm(qd[-1])), "thetad": abs(r["thetad"][-1])}, "rest", th)
    out.details.update({"theta_end": float(r["theta"][-1]), "Y_end": float(r["Y"][-1])})
    return out


def finger_constraint(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    qr = np.maximum(np.abs(r["Q"]), np.abs(r["R"]))
    k = int(np.argmax(qr))
    lim = th["constraint.max_QR"]
    return CheckResult("constraint", bool(qr[k] <= lim), float(qr[k]), lim, where=float(r.t[k]),
                       message=f"max |Q| = {np.abs(r['Q']).max():.3g} m, max |R| = {np.abs(r['R']).max():.3g} m",
                       details={"max_Q": float(np.abs(r["Q"]).max()), "max_R": float(np.abs(r["R"]).max())})


def slip_velocities(r: RunResult, s: FingerScenario) -> tuple[np.ndarray, np.ndarray]:
    """Relative velocity of the finger's and the object's material points at the contact,
    tangential and normal, from q, q̇, θ, θ̇ and Ȯ0 (not from R)."""
    pm = s.plant_model()
    q, qd = r.stack(("q[1]", "q[2]", "q[3]")), r.stack(QD3)
    th_, thd, xd, yd = r["theta"], r["thetad"], r["x0d"], r["y0d"]
    out = np.array([pm.slip(q[i], qd[i], th_[i], thd[i], (xd[i], yd[i])) for i in range(len(r.t))])
    return out[:, 0], out[:, 1]


def rolling(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    """Rolling without slipping: the tangential relative velocity at the contact stays ~0."""
    vt, vn = slip_velocities(r, s)
    k = int(np.argmax(np.abs(vt)))
    lim = th["rolling.max_slip_speed"]
    dist = float(_trap(r.t, np.abs(vt))[-1])
    return CheckResult("rolling", bool(abs(vt[k]) <= lim), float(abs(vt[k])), lim, where=float(r.t[k]),
                       message=f"max slip speed {abs(vt[k]):.3g} m/s, slip distance {dist:.3g} m, "
                               f"max normal relative speed {np.abs(vn).max():.3g} m/s",
                       details={"slip_distance_m": dist, "max_normal_speed": float(np.abs(vn).max())})


def finger_contact(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    return _lift_off(r, r["f"], th["contact.min_f"], "f", "the finger would lift off the object")


def friction(r: RunResult, s: FingerScenario, th: dict) -> CheckResult:
    """The friction coefficient the rolling contact needs, max |λ| / f (where f > 0)."""
    f, lam = r["f"], r["lambda"]
    pos = f > 0
    if not pos.any():
        return CheckResult("friction", False, float("inf"), th["friction.mu_max"], message="f is never positive")
    mu = np.where(pos, np.abs(lam) / np.where(pos, f, 1.0), 0.0)
    k = int(np.argmax(mu))
    lim = th["friction.mu_max"]
    return CheckResult("friction", bool(mu[k] <= lim), float(mu[k]), lim, where=float(r.t[k]),
                       message=f"rolling needs a friction coefficient of at least {mu[k]:.3g} (max |lambda|/f at "
                               f"t = {r.t[k]:.4g} s); final |lambda|/f = {mu[-1]:.3g}",
                       details={"mu_end": float(mu[-1])})


def finger_checks(r: RunResult, s: FingerScenario, th: dict, linearizer=None) -> list[CheckResult]:
    """All checks of one finger run (the same rules for early stops as :func:`handwriting_checks`)."""
    final = "rest" if s.gains().beta == 0 else "posture"
    out = [run_completed(r, s, th)]
    names = ["lyapunov", final, "constraint", "rolling", "contact", "friction"] + (
        ["stability"] if linearizer is not None else [])
    if len(r.t) < 2:
        return out + [_failed_run(n, r) for n in names]
    out.append(finger_lyapunov(r, s, th))
    out.append((rest if final == "rest" else posture)(r, s, th) if r.ok else _failed_run(final, r))
    out += [finger_constraint(r, s, th), rolling(r, s, th), finger_contact(r, s, th), friction(r, s, th)]
    if linearizer is not None:
        out.append(_stability_or_failure(r, s, th, linearizer))
    return out


def _stability_or_failure(r, s, th, linearizer) -> CheckResult:
    if not r.ok:
        return _failed_run("stability", r)
    try:
        return stability(r, s, th, linearizer)
    except Exception as exc:
        return CheckResult("stability", False, float("nan"), th["stability.zero_mode_tol"],
                           message=f"linearisation failed: {exc}")


def run_checks(r: RunResult, s, th: dict, linearizer=None) -> list[CheckResult]:
    """The checks of the scenario's system (handwriting robot or finger)."""
    if isinstance(s, FingerScenario):
        return finger_checks(r, s, th, linearizer)
    return handwriting_checks(r, s, th, linearizer)

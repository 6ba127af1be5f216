"""The generic checks against independent computations of what they report (names, metrics,
thresholds, where, the details reports read), on made-up signals, boundaries included.

Written to kill the mutants of ``harness/checks.py`` that survived the one-criterion tests
(``benchmarks/mutation.py``): a check that gets its verdict right by accident and its numbers
wrong is a defect too.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from harness import checks as C
from harness.checks.core import _not_positive

T = np.linspace(0.0, 2.0, 401) ** 1.5 / 2.0 ** 0.5      # non-uniform samples from 0 to 2
TH = {"lyapunov.max_rise_rel": 1e-3, "lyapunov.identity_residual_rel": 1e-2, "lyapunov.balance_tol_factor": 10,
      "energy.balance_tol_factor": 10, "nullspace.share_max": 0.25, "nullspace.drift_max": 0.1,
      "nullspace.min_path": 1e-8,
      "constraint.max_phi": 1e-6, "m1.x_err": 1e-4, "m1.y_err": 2e-4}


def test_trapezoid_is_scipys_cumulative_trapezoid():
    f = np.sin(3 * T) + T ** 2
    assert np.allclose(C.trapezoid(T, f), cumulative_trapezoid(f, T, initial=0.0), rtol=0, atol=1e-14)


def test_energy_balance_reports_the_exact_residual():
    Em = 1.3 + 0.5 * np.sin(3 * T) ** 2                # E_m(0) ≠ 0
    Wd = 0.2 * T
    Wcon = 0.05 * np.sin(T)                            # constraint work that matters
    Win = (Em - Em[0]) + Wd - Wcon
    c = C.energy_balance(T, Em, Win, Wd, Wcon, TH)
    assert c.name == "energy_balance" and c.passed and c.metric < 1e-14 and c.threshold == 10 * C.DEFAULT_TOLERANCE
    assert C.energy_balance(T, Em, Win, Wd, Wcon, TH, tolerance=1e-6).threshold == 10 * 1e-6   # follows the tolerance
    bump = 3e-6 * np.exp(-((T - 1.2) / 0.05) ** 2)      # a known imbalance at t = 1.2 s
    c = C.energy_balance(T, Em, Win + bump, Wd, Wcon, TH)
    terms = (Em - Em[0], Win + bump, Wd, Wcon)          # the larger of the largest term and Σ total variations
    scale = max(max(np.abs(x).max() for x in terms), sum(np.abs(np.diff(x)).sum() for x in terms))
    j = int(np.argmax(np.abs(bump)))
    assert not c.passed and c.metric == pytest.approx(np.abs(bump).max() / scale, rel=1e-12)
    assert c.where == T[j] and c.details["residual_J"] == pytest.approx(-bump[j], rel=1e-12)
    assert c.details["scale_J"] == pytest.approx(scale, rel=1e-15)
    assert (c.details["W_in_end"], c.details["W_d_end"], c.details["W_con_end"]) == (
        float((Win + bump)[-1]), float(Wd[-1]), float(Wcon[-1]))
    at = C.energy_balance(T, Em, Win + bump, Wd, Wcon, {**TH, "energy.balance_tol_factor": 1.0}, tolerance=c.metric)
    assert at.passed                                   # the threshold itself passes
    z = np.zeros_like(T)
    still = C.energy_balance(T, z, z, z, z, TH)        # nothing moves: a closed balance, not 0/0
    assert still.passed and still.metric == 0.0


def test_lyapunov_split_reports_the_exact_terms():
    V = 2.0 * np.exp(-T)
    D = 1.2 * (V[0] - V)
    S = 0.15 * (V[0] - V)
    W = 0.03 * np.sin(4 * T)                           # constraint work
    G = (V - V[0]) + D - S - W                         # the model-error work that closes it
    c = C.lyapunov_split(T, V, D, S, W, TH, model_work=G, label="E", sym="E")
    assert c.name == "lyapunov" and c.passed and c.details["balance_rel"] < 1e-14 and c.metric == 0.0
    assert c.threshold == TH["lyapunov.max_rise_rel"] and c.details["balance_threshold"] == 10 * C.DEFAULT_TOLERANCE
    assert c.criterion == "rise"
    assert c.details["E0"] == 2.0 and c.details["E_end"] == float(V[-1])
    assert c.details["dissipation_end"] == float(D[-1]) and c.details["sampling_work_end"] == float(S[-1])
    assert c.details["constraint_work_end"] == float(W[-1]) and c.details["model_work_end"] == float(G[-1])
    assert c.details["S_over_D_end"] == pytest.approx(0.125, rel=1e-12)
    assert c.details["S_over_D_max"] == pytest.approx(0.125, rel=1e-9)
    # the model-error work left out: the balance opens by exactly G
    c = C.lyapunov_split(T, V, D, S, W, TH)
    scale = max(2.0, np.abs(D).max(), np.abs(S).max(), np.abs(W).max(),
                sum(np.abs(np.diff(x)).sum() for x in (V, D, S, W)))
    assert not c.passed and c.details["balance_rel"] == pytest.approx(np.abs(G).max() / scale, rel=1e-12)
    assert c.details["balance_where"] == T[int(np.argmax(np.abs(G)))]
    # a rise: metric and where are the largest V(t) − min V(s ≤ t), relative to V(0)
    V2 = V + 0.3 * np.exp(-((T - 1.0) / 0.1) ** 2)
    rise = V2 - np.minimum.accumulate(V2)
    c = C.lyapunov_split(T, V2, D, S, W + (V2 - V), TH, model_work=G)
    assert not c.passed and c.metric == pytest.approx(rise.max() / 2.0, rel=1e-12) and c.where == T[np.argmax(rise)]
    assert c.details["balance_rel"] < 1e-14
    at = C.lyapunov_split(T, V2, D, S, W + (V2 - V), {**TH, "lyapunov.max_rise_rel": c.metric}, model_work=G)
    assert at.passed                                   # the threshold itself passes
    # V(0) = 0 (a start at rest on the manifold): relative to the largest |V|, not to 0
    V3 = np.sin(np.pi * T / 2) ** 2 * 0.5
    c = C.lyapunov_split(T, V3, np.zeros_like(T), V3, np.zeros_like(T), TH)
    assert c.details["V0"] == V3.max() and c.metric == pytest.approx(1.0, rel=1e-12)
    # sampling work larger than the dissipation late in the run: S/D of the totals and its maximum
    S4 = 1.5 * D * (T / 2.0)
    c = C.lyapunov_split(T, V, D, S4, (V - V[0]) + D - S4, TH)
    assert c.details["S_over_D_end"] == pytest.approx(1.5, rel=1e-12)
    assert c.details["S_over_D_max"] == pytest.approx(1.5, rel=1e-9)


def test_identity_lyapunov_reports_the_exact_residual():
    V = 2.0 * np.exp(-T)
    bump = 0.01 * np.exp(-((T - 0.7) / 0.05) ** 2)
    c = C.lyapunov(T, V, (V[0] - V) + bump, TH, sym="E")
    first = c.details["identity_residual_rel"]
    assert c.name == "lyapunov" and c.passed and c.threshold == TH["lyapunov.max_rise_rel"]
    assert c.details["identity_residual_rel"] == pytest.approx(bump.max() / 2.0, rel=1e-12)
    assert c.details["identity_residual_where"] == T[int(np.argmax(bump))] and c.details["E0"] == 2.0
    c = C.lyapunov(T, V, (V[0] - V) + 10 * bump, TH)
    assert c.fails and c.criterion == "identity" and c.metric == c.details["identity_residual_rel"]
    assert c.details["rise_rel"] == 0.0 and c.threshold == TH["lyapunov.identity_residual_rel"]
    at = C.lyapunov(T, V, (V[0] - V) + bump, {**TH, "lyapunov.identity_residual_rel": first})
    assert at.passed
    V0 = np.sin(np.pi * T / 2) ** 2 * 0.5              # V(0) = 0
    c = C.lyapunov(T, V0, np.zeros_like(T), TH)
    assert c.details["V0"] == V0.max() and c.metric == pytest.approx(1.0, rel=1e-12)


def test_converges_reports_the_worst_final_value():
    err = np.exp(-3 * T)
    c = C.converges(T, {"x_err": 0.5e-4, "y_err": 1.8e-4}, "m1", TH, error=err)
    assert c.name == "m1" and c.passed and c.metric == 1.8e-4 and c.threshold == 2e-4 and c.where == T[-1]
    assert c.details["worst"] == "y_err" and c.details["x_err"] == 0.5e-4
    assert c.details["settle_2pct_s"] == C.settle_time(T, err, 0.02)
    above = np.nonzero(err > 0.02)[0]
    assert c.details["settle_2pct_s"] == T[above[-1] + 1]
    assert c.details["settle_5pct_s"] == T[np.nonzero(err > 0.05)[0][-1] + 1]
    assert C.converges(T, {"x_err": 1e-4}, "m1", TH).passed                 # at the threshold
    c = C.converges(T, {"x_err": 1.01e-4, "y_err": 1e-5}, "m1", TH)
    assert not c.passed and "x_err" in c.message and "y_err" not in c.message


def test_settle_time_cases():
    assert C.settle_time(T, np.zeros_like(T), 0.02) == 0.0
    grow = np.exp(T)
    assert C.settle_time(T, grow, 0.02) == float("inf")
    bump = np.where(T > 0, np.exp(-((T - 1.0) / 0.1) ** 2), 0.0)   # starts at 0: relative to its maximum
    assert C.settle_time(T, bump, 0.5) == T[np.nonzero(bump > 0.5)[0][-1] + 1]


def test_bounded_and_stays_above_report_exact_numbers():
    phi = 1e-7 * np.sin(5 * T)
    other = np.where(T > 1.5, -3e-7, 0.0)
    c = C.bounded(T, {"phi": phi, "psi": other}, "constraint.max_phi", TH)
    assert c.name == "constraint" and c.passed and c.metric == pytest.approx(3e-7) and c.threshold == 1e-6
    assert c.where == T[np.nonzero(T > 1.5)[0][0]]
    assert c.details == {"max_phi": float(np.abs(phi).max()), "max_psi": 3e-7}
    assert C.bounded(T, {"phi": np.full_like(T, 1e-6)}, "constraint.max_phi", TH).passed     # at the limit
    lam = 0.5 + 0.6 * np.cos(3 * T)                    # dips below 0 between t = 0.64 and 1.45 s
    c = C.stays_above(T, lam, 0.0, sym="lambda", what="lift-off")
    below = lam <= 0
    assert c.name == "contact" and not c.passed and c.metric == lam.min() and c.where == T[np.argmin(lam)]
    assert c.details["time_below_s"] == pytest.approx(float(np.diff(T, append=T[-1])[below].sum()), rel=1e-15)
    assert c.details["first_below_s"] == T[np.argmax(below)] and c.details["samples"] == len(T)
    ok = C.stays_above(T, lam + 0.2, 0.0, sym="lambda", what="lift-off")
    assert ok.passed and ok.details["first_below_s"] is None and ok.details["time_below_s"] == 0.0
    touch = C.stays_above(T, np.abs(np.sin(T)), 0.0, sym="f", what="x")   # touches 0 at t = 0: not above
    assert not touch.passed


def test_nullspace_reports_the_exact_share_drift_and_ranges():
    P = np.diag([1.0, 0.0])
    proj = lambda q: np.repeat(P[None], len(q), axis=0)
    q = np.column_stack([0.2 * np.sin(2 * T), 1.0 + T])
    qd = np.column_stack([0.4 * np.cos(2 * T), np.ones_like(T)])
    c = C.nullspace(T, q, qd, proj, TH)
    path = cumulative_trapezoid(np.linalg.norm(qd, axis=1), T)[-1]
    share = cumulative_trapezoid(np.abs(qd[:, 0]), T)[-1] / path
    drift = abs(cumulative_trapezoid(qd[:, 0], T)[-1]) / path
    nq, ndq = (q ** 2).sum(1), q[:, 0] ** 2
    assert c.name == "nullspace" and c.metric == pytest.approx(share, rel=1e-12) and c.threshold == 0.25
    assert c.details["drift"] == pytest.approx(drift, rel=1e-12) and c.details["path_rad"] == pytest.approx(path)
    assert c.details["norm_q2_range"] == pytest.approx(np.ptp(nq))          # Fig 8's quantities, reported
    assert c.details["norm_dq2_range"] == pytest.approx(np.ptp(ndq))
    assert c.details["drift_threshold"] == 0.1
    assert c.passed == (share <= 0.25 and drift <= 0.1)
    at = C.nullspace(T, q, qd, proj, {**TH, "nullspace.share_max": c.metric, "nullspace.drift_max": c.details["drift"]})
    assert at.passed
    rest = C.nullspace(T, np.zeros((len(T), 2)), np.zeros((len(T), 2)), proj, TH)
    assert rest.verdict == "inconclusive" and rest.criterion == "path" and "no motion" in rest.message


def test_each_term_of_a_balance_can_set_its_scale():
    """The residual is relative to the largest term, whichever it is."""
    z = np.zeros_like(T)
    bump = 1e-9 * np.exp(-((T - 1.0) / 0.05) ** 2)
    ramp = 0.3 * T
    for i in range(4):                                   # E_m, W_in, W_d, W_con in turn the largest
        terms = [0.01 * T, 0.01 * T, 0.01 * T, 0.01 * T]
        terms[i] = ramp
        Em, Win, Wd, Wc = terms
        Em = Em - Em[0]
        Win = Em + Wd - Wc + bump                        # closes but for the bump
        c = C.energy_balance(T, Em, Win, Wd, Wc, TH)
        scale = max(max(np.abs(x).max() for x in (Em, Win, Wd, Wc)),
                    sum(np.abs(np.diff(x)).sum() for x in (Em, Win, Wd, Wc)))
        assert c.details["scale_J"] == pytest.approx(scale, rel=1e-15)
        assert c.metric == pytest.approx(np.abs(bump).max() / scale, rel=1e-6)
    V = 1e-3 * np.exp(-T)                                # V(0) smaller than every other term
    for i in range(4):                                   # D, S, W_con, G in turn the largest
        terms = [0.01 * T, 0.01 * T, 0.01 * T, 0.01 * T]
        terms[i] = ramp
        D, S, W, G = terms
        G = (V - V[0]) + D - S - W + bump
        c = C.lyapunov_split(T, V, D, S, W, TH, model_work=G)
        scale = max(1e-3, *(np.abs(x).max() for x in (D, S, W, G)),
                    sum(np.abs(np.diff(x)).sum() for x in (V, D, S, W, G)))
        assert c.details["balance_rel"] == pytest.approx(np.abs(bump).max() / scale, rel=1e-6)
    small = 1e-2 * bump
    c = C.lyapunov_split(T, V, z, z, z, TH, model_work=V - V[0] + small)
    scale = max(1e-3, np.abs(V - V[0] + small).max(), 2 * np.abs(np.diff(V)).sum() + np.abs(np.diff(small)).sum())
    assert c.passed and c.details["balance_rel"] == pytest.approx(1e-11 / scale, rel=1e-4)
    first = c.details["balance_rel"]
    assert C.lyapunov_split(T, V, z, z, z, {**TH, "lyapunov.balance_tol_factor": 1.0}, tolerance=first,
                            model_work=V - V[0] + small).passed


def test_lyapunov_split_ratio_with_no_dissipation():
    """Flipped damping reports D < 0: S/D is not a ratio of magnitudes then; the totals decide."""
    V = 1.0 + 0.5 * T
    D = -0.5 * T
    c = C.lyapunov_split(T, V, D, np.zeros_like(T), np.zeros_like(T), TH)
    assert np.isnan(c.details["S_over_D_end"]) and np.isnan(c.details["S_over_D_max"]) and not c.passed
    assert "S/D undefined: D ≤ 0" in c.message and "−-" not in c.message and "D = -" in c.message
    assert c.to_dict()["details"]["S_over_D_end"] == "nan"
    c = C.lyapunov_split(T, V, np.zeros_like(T), 0.5 * T, np.zeros_like(T), TH)
    assert np.isnan(c.details["S_over_D_end"]) and "S/D = 0" not in c.message


def test_the_identity_lyapunov_rise_at_its_threshold_passes():
    V = 1.0 - 0.1 * T + 0.2 * np.exp(-((T - 1.0) / 0.1) ** 2)
    first = C.lyapunov(T, V, np.zeros_like(T), {**TH, "lyapunov.identity_residual_rel": 1.0})
    assert C.lyapunov(T, V, np.zeros_like(T), {**TH, "lyapunov.identity_residual_rel": 1.0,
                                              "lyapunov.max_rise_rel": first.metric}).passed


def test_settle_time_measures_from_the_initial_error_even_below_its_maximum():
    err = np.where(T < 0.5, 0.2 + T, 0.7 * np.exp(-4 * (T - 0.5)))   # rises to 0.7, then decays
    above = np.nonzero(err > 0.05 * err[0])[0]
    assert C.settle_time(T, err, 0.05) == T[above[-1] + 1]


def test_stays_above_counts_a_touch_and_the_last_sample():
    lam = np.where(T < 1.5, 1.0, 0.0)                    # exactly at the limit from t = 1.5 s to the end
    c = C.stays_above(T, lam, 0.0, sym="lambda", what="x")
    below = T >= 1.5
    assert not c.passed and c.details["first_below_s"] == T[np.argmax(below)]
    assert c.details["time_below_s"] == pytest.approx(T[-1] - T[np.argmax(below)], rel=1e-12)
    assert f"for {(T[-1] - T[np.argmax(below)]) * 1e3:.3g} ms" in c.message
    lam = np.where(T < 1.5, 1.0, -0.1)
    assert not C.stays_above(T, lam, 0.0, sym="lambda", what="x").passed


def test_nullspace_of_a_small_motion():
    """Motions much smaller than 1 rad are judged like large ones (no absolute cut-off)."""
    P = np.diag([1.0, 0.0])
    proj = lambda q: np.repeat(P[None], len(q), axis=0)
    q = np.column_stack([0.6 + 1e-3 * T, 0.3 + 1e-4 * T])     # mostly null-space motion, tiny
    qd = np.column_stack([1e-3 * np.ones_like(T), 1e-4 * np.ones_like(T)])
    c = C.nullspace(T, q, qd, proj, TH)
    assert not c.passed and c.metric == pytest.approx(1e-3 / np.hypot(1e-3, 1e-4), rel=1e-9)
    assert c.details["drift"] == pytest.approx(1e-3 / np.hypot(1e-3, 1e-4), rel=1e-9)


def test_a_rise_is_relative_to_v0_also_below_one_joule():
    """V(0) = 0.4 J and a rise above it: the metric is the rise over V(0), not over max |V|."""
    V = 0.4 * np.exp(-T) + 0.5 * np.exp(-((T - 1.0) / 0.1) ** 2)
    rise = (V - np.minimum.accumulate(V)).max()
    z = np.zeros_like(T)
    for c in (C.lyapunov_split(T, V, z, V - V[0], z, TH), C.lyapunov(T, V, -(V - V[0]), TH)):
        assert c.metric == pytest.approx(rise / 0.4, rel=1e-12) and c.details["V0"] == 0.4


# ---- issue 25: the tail fit, the convergence fields, the positivity test, against independent sums --------
def _independent_tail(t, d, windows=10):
    """What tail_decay computes, written out: window maxima over the last half, np.polyfit of
    their logs against the window centres over all windows and over the later half."""
    from scipy.stats import t as student

    t0 = t[-1] - 0.5 * (t[-1] - t[0])
    edges = np.linspace(t0, t[-1], windows + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    env = []
    for w in range(windows):
        inside = (t >= edges[w]) & ((t < edges[w + 1]) if w < windows - 1 else (t <= edges[w + 1]))
        env.append(d[inside].max())
    y = np.log(np.array(env))

    def fit(x, yy):
        b, a = np.polyfit(x, yy, 1)
        res = yy - (a + b * x)
        se = np.sqrt(res @ res / (len(x) - 2) / ((x - x.mean()) @ (x - x.mean())))
        return b, se, b + student.ppf(0.975, len(x) - 2) * se, a

    b, se, up, _ = fit(centres, y)
    late = centres >= centres[windows // 2]
    bl, _, upl, al = fit(centres[late], y[late])
    level = np.exp(al + bl * t[-1])
    proj = t[-1] + np.log(level) / -bl if bl < 0 and level > 1 else (t[-1] if bl < 0 else np.inf)
    return b, se, up, bl, upl, level, proj


def test_tail_decay_is_an_independent_least_squares_fit_of_the_window_maxima():
    t = np.linspace(0.0, 10.0, 2001)
    d = 50.0 * np.exp(-0.4 * t) * (1 + 0.2 * np.cos(5 * t)) + 1e-3 * np.sin(17 * t) ** 2
    fit = C.tail_decay(t, d)
    b, se, up, bl, upl, level, proj = _independent_tail(t, d)
    assert fit.rate == pytest.approx(b, rel=1e-9) and fit.rate_se == pytest.approx(se, rel=1e-6)
    assert fit.rate_upper == pytest.approx(up, rel=1e-9) and fit.rate_late == pytest.approx(bl, rel=1e-9)
    assert fit.rate_late_upper == pytest.approx(upl, rel=1e-9) and fit.level_end == pytest.approx(level, rel=1e-9)
    assert fit.projected_s == pytest.approx(proj, rel=1e-9) and fit.windows == 10 and fit.converging
    assert fit.projected_s > t[-1]
    below = 0.5 * np.exp(-0.4 * t)                        # already below the tolerance at the end: no delay
    assert C.tail_decay(t, below).projected_s == t[-1]
    plateau = 2.0 + np.exp(-t)                            # a decay that slows down: not converging
    f = C.tail_decay(t, plateau)
    assert f.rate < 0 and not f.converging and f.rate_late > 0.5 * f.rate
    grow = np.exp(0.1 * t)
    g = C.tail_decay(t, grow)
    assert g.rate > 0 and not g.converging and g.projected_s == np.inf
    assert C.tail_decay(t[:30], d[:30]) is None           # fewer than 2 samples per window in the tail


def test_converges_reports_its_settle_time_projection_and_deciding_residual_exactly():
    t = np.linspace(0.0, 4.0, 801)
    x = 3e-4 * np.exp(-2.0 * t)
    y = 5e-5 * np.ones_like(t)
    c = C.converges(t, {"x_err": x, "y_err": y}, "m1", TH)
    dist = np.maximum(np.abs(x) / TH["m1.x_err"], np.abs(y) / TH["m1.y_err"])
    above = np.nonzero(dist > 1.0)[0]
    assert c.passed and c.details["settled"] is True and c.details["settle_s"] == t[above[-1] + 1]
    assert c.criterion == "x_err" or c.criterion == "y_err"
    worst = max(("x_err", "y_err"), key=lambda k: {"x_err": x, "y_err": y}[k][-1] / TH[f"m1.{k}"])
    assert c.criterion == worst and c.metric == {"x_err": x, "y_err": y}[worst][-1]
    assert c.threshold == TH[f"m1.{worst}"] and c.where == t[-1] and f"{c.details['settle_s']:.4g}" in c.message
    slow = 5e-3 * np.exp(-0.5 * t)
    c = C.converges(t, {"x_err": slow, "y_err": y}, "m1", TH)
    fit = C.tail_decay(t, np.maximum(slow / TH["m1.x_err"], y / TH["m1.y_err"]))
    assert c.verdict == "inconclusive" and c.details["settled"] is False and c.details["settle_s"] == np.inf
    assert c.details["projected_settle_s"] == fit.projected_s and c.details["tail_rate"] == fit.rate
    assert c.details["tail_rate_se"] == fit.rate_se and c.details["tail_rate_upper"] == fit.rate_upper
    assert c.metric == slow[-1] and c.threshold == TH["m1.x_err"] and c.criterion == "x_err"
    assert f"{fit.projected_s:.3g}" in c.message and f"x_err = {slow[-1]:.3g} > " in c.message
    stuck = 5e-3 * np.ones_like(t)
    c = C.converges(t, {"x_err": stuck, "y_err": y}, "m1", TH)
    assert c.fails and c.message.startswith("not converging: x_err") and "does not decay" in c.message
    c = C.converges(t, {"x_err": 5e-3, "y_err": 1e-6}, "m1", TH)       # final values only: no tail to read
    assert c.fails and c.message.startswith("not converged: x_err") and "settled" not in c.details


def test_positivity_of_v_at_round_off_and_beyond():
    z = np.zeros_like(T)
    V = 1.0 - T / T[-1]                                   # reaches exactly 0 at the end: positive semi-definite
    assert _not_positive(T, V, "V") == ""
    assert _not_positive(T, V - 1e-13, "V") == ""       # round-off of V's size
    msg = _not_positive(T, V - 1e-11, "V")
    assert msg.startswith("V is not positive definite: V = ") and f"t = {T[-1]:.4g} s" in msg
    assert _not_positive(T, z, "V") == ""               # at rest on the minimum
    rises = np.sin(np.pi * T / T[-1]) ** 2
    assert "V(0) = 0" in _not_positive(T, rises, "V")
    c = C.lyapunov_split(T, V - 0.01, z, z, z, TH)
    assert c.fails and c.criterion == "positive" and c.metric == pytest.approx(-0.01) and c.threshold == 0.0

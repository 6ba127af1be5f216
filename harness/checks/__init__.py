"""Generic verification checks: each takes signals, never a plant, and returns a typed
:class:`CheckResult`.

A system composes them with its own signals (``harness/systems/*/checks.py``):

:func:`energy_balance`  the plant's energy balance E_m(t) − E_m(0) = W_in − W_d + W_con from its
                        own work integrals: a physics test of any plant FMU, for any input.
:func:`lyapunov_split`  a Lyapunov-like function V non-increasing, and its change split exactly
                        into dissipation, sampling work, constraint work and model-error work.
:func:`lyapunov`        the same for a plant without work integrals: V non-increasing, and the
                        identity V(t) − V(0) + D(t) = 0 with a dissipated energy D the system
                        declares (a quadrature: O(h) under sample-and-hold).
:func:`converges`       named residuals against thresholds: settled (with the settle time), or
                        judged by the tail's decay (inconclusive: converging; fail: not).
:func:`bounded`         the largest |residual| over the run (constraint residuals).
:func:`stays_above`     a sign condition over the run (a contact force that may only push).
:func:`nullspace`       the share and the net drift of the joint path in the null space of a
                        Jacobian the system provides.
:func:`stability`       poles of the closed loop linearised at the equilibrium nearest the final
                        state (the eigenvalues python-control gives); none near it: inconclusive.

Every check gives pass, fail or inconclusive (:class:`CheckResult`), with its cause.
:func:`run_completed`   the run reached its horizon.
:func:`rate_bounded`    a signal's rate of change within a bound.

Thresholds come from ``thresholds.toml`` next to this module (one config, the names
``<check>.<quantity>``) and a system's own defaults, overridden by a scenario's
``[thresholds]`` and then by the command line.
"""
from __future__ import annotations

from harness.checks.bounds import bounded, stays_above
from harness.checks.convergence import TailFit, converges, tail_decay
from harness.checks.core import (
           DEFAULT_TOLERANCE,
           DEFAULTS_FILE,
           OUTCOMES,
           CheckResult,
           balance_limit,
           damping_work,
           default_thresholds,
           failed,
           missing_outputs,
           outcome,
           read_thresholds,
           run_completed,
           settle_time,
           thresholds_for,
           trapezoid,
)
from harness.checks.declare import Check, check_names, names_of, run_checks, run_declared, with_linearised
from harness.checks.energy import energy_balance
from harness.checks.lyapunov import lyapunov, lyapunov_split
from harness.checks.nullspace import nullspace
from harness.checks.rate import rate_bounded
from harness.checks.stability import canonical_poles, equilibrium, stability

__all__ = ["Check", "check_names", "names_of", "run_declared", "with_linearised", "rate_bounded", "read_thresholds",
           "CheckResult", "default_thresholds", "thresholds_for", "run_checks", "run_completed", "lyapunov",
           "converges", "bounded", "stays_above", "nullspace", "stability", "failed", "settle_time", "trapezoid",
           "damping_work", "energy_balance", "lyapunov_split", "missing_outputs", "DEFAULTS_FILE", "OUTCOMES",
           "outcome", "DEFAULT_TOLERANCE", "balance_limit", "TailFit", "tail_decay", "canonical_poles", "equilibrium"]

"""A system's checks as one list: :class:`Check` declares a check once, and that list gives both
the names a run of a scenario gets (report columns, store columns) and the run order.

Every run gets ``run`` (:func:`~harness.checks.core.run_completed`) first; then each declared
check in its order. A run that recorded fewer than two samples fails every check with its
reason; a check with ``needs_complete`` fails on a run that stopped early; a ``linearised``
check runs only when the loop can be linearised.
"""
from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any

from harness.checks.core import CheckResult, failed, missing_outputs, run_completed
from harness.sim.result import RunResult
from harness.spec import registry

__all__ = ["Check", "names_of", "run_declared", "run_checks", "with_linearised", "check_names"]


@dataclass(frozen=True)
class Check:
    """One check of a system.

    Attributes
    ----------
    name : str
        The check's name (its column in reports and stores; thresholds ``<name>.<quantity>``).
    function : callable
        ``function(result, scenario, thresholds) -> CheckResult``; with ``linearised``,
        ``function(result, scenario, thresholds, linearizer)``.
    signals : tuple of str
        The plant outputs it reads: a plant FMU without one of them fails the check, naming them.
    when : callable, optional
        ``when(scenario) -> bool``: whether runs of this scenario get the check (default: all).
    needs_complete : bool
        A run that stopped early fails it with its reason (a convergence judged at the end).
    linearised : bool
        It needs the closed loop's linearisation; left out when there is none.
    missing : str
        What the failure for a missing output says the check cannot do.
    """

    name: str
    function: Callable[..., CheckResult]
    signals: tuple[str, ...] = ()
    when: Callable[[Any], bool] | None = None
    needs_complete: bool = False
    linearised: bool = False
    missing: str = "it cannot be judged"

    def applies(self, scenario: Any) -> bool:
        """Whether a run of ``scenario`` gets this check."""
        return self.when is None or bool(self.when(scenario))


def names_of(checks: Sequence[Check], scenario: Any) -> tuple[str, ...]:
    """The check names a run of ``scenario`` gets, in report order (``run`` first)."""
    return ("run",) + tuple(c.name for c in checks if c.applies(scenario))


def run_declared(checks: Sequence[Check], r: RunResult, s: Any, th: dict,
                 linearizer: Callable | None = None, only: Collection[str] | None = None) -> list[CheckResult]:
    """Every declared check of one run, in order (``only``: just the checks of those names, after
    ``run``).

    A run that stopped early is still checked on the samples it recorded (so that a rising
    Lyapunov-like function shows up), and fails ``run`` and the ``needs_complete`` checks
    with its reason.
    """
    todo = [c for c in checks if c.applies(s) and (linearizer is not None or not c.linearised)
            and (only is None or c.name in only)]
    return [run_completed(r, s.horizon)] + [_one(c, r, s, th, linearizer) for c in todo]


def _one(c: Check, r: RunResult, s: Any, th: dict, linearizer: Callable | None) -> CheckResult:
    """One declared check of one run."""
    if len(r.t) < 2 or (c.needs_complete and not r.ok):
        return failed(c.name, r)
    lack = missing_outputs(r, c.signals, c.name, c.missing) if c.signals else None
    if lack is not None:
        return lack
    return c.function(r, s, th, linearizer) if c.linearised else c.function(r, s, th)


def with_linearised(r: RunResult, s: Any, th: dict, linearizer: Callable, checks: list[CheckResult]
                    ) -> list[CheckResult]:
    """``run_checks(r, s, th, linearizer)`` from ``checks = run_checks(r, s, th)`` (made
    without the linearisation): the linearised checks are added in their places, the others
    taken as they are (they do not read the linearisation). A system with a check function
    of its own is checked again whole."""
    declared = registry.of(s).checks
    if not isinstance(declared, tuple):
        return declared(r, s, th, linearizer)
    have = {c.name: c for c in checks}
    out = [checks[0]]
    for c in declared:
        if c.applies(s):
            out.append(_one(c, r, s, th, linearizer) if c.linearised else have[c.name])
    return out


def run_checks(r: RunResult, s: Any, th: dict, linearizer: Callable | None = None,
               only: Collection[str] | None = None) -> list[CheckResult]:
    """The checks of the scenario's system (:attr:`harness.spec.system.System.checks`: its list of
    :class:`Check`, or a function of its own). ``only``: just the declared checks of those names
    (a system with a function of its own is checked whole either way)."""
    declared = registry.of(s).checks
    if isinstance(declared, tuple):
        return run_declared(declared, r, s, th, linearizer, only)
    return declared(r, s, th, linearizer)


def check_names(s: Any) -> tuple[str, ...]:
    """The check names a run of scenario ``s`` gets, in report order."""
    sys_ = registry.of(s)
    if isinstance(sys_.checks, tuple) or sys_.check_names is None:
        return names_of(tuple(sys_.checks) if isinstance(sys_.checks, tuple) else (), s)
    return tuple(sys_.check_names(s))

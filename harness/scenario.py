"""Scenario files: gains, targets, initial state and run settings in plain TOML.

A scenario describes one closed-loop run, or a sweep of runs when it has a ``[sweep]``
table (each key a dotted path, each value a list; runs are the cartesian product).
Unknown keys, wrong types and out-of-range values raise
:class:`~harness.errors.ScenarioError` naming the file and the key.

Example (``scenarios/handwriting_eq5.toml``)::

    name = "handwriting_eq5"
    model = "HandwritingRobot"
    horizon = 5.0
    step = 1e-4
    [controller]
    law = "eq5"
    k = 15.0
"""
from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .controller import AdaptiveController, Controller, Eq5Controller, HandwritingGains
from .errors import ScenarioError
from .kinematics import ArmModel

#: CONVENTIONS.md initial posture (pen at (0, 0.0912, 0) m, pen link vertical)
Q0 = (0.0, -1.221719190373, -1.593618307854, -0.326255155362)
LAWS = ("eq5", "adaptive")
FAULTS = ("none", "flip_damping", "drop_gravity")


@dataclass(frozen=True)
class ControllerSpec:
    law: str = "eq5"
    k: float = 15.0
    c: float = 0.02
    lambda_d: float = 0.5
    #: x_d = x(q0) + target_offset (Table 4: +0.03 m in x and y); ignored when x_d is given
    target_offset: tuple[float, float] = (0.03, 0.03)
    x_d: tuple[float, float] | None = None
    gamma: float = 500.0
    alpha: float = 50.0
    #: Θ̂(0) as a fraction of the nominal Θ (1.0 = exact, 0.8, 0 = none) or three numbers
    theta_hat0: float | tuple[float, float, float] = 1.0
    #: nominal model of the controller (Table 1 unless given)
    l: tuple[float, float, float, float] = ArmModel.l
    m: tuple[float, float, float, float] = ArmModel.m
    g0: float = 9.81
    #: deliberate fault for self-tests of the checks: "none", "flip_damping", "drop_gravity"
    fault: str = "none"


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run (or, with ``sweep``, a family of runs)."""

    name: str
    model: str = "HandwritingRobot"
    description: str = ""
    fmi_version: int = 2
    interface: str = "CS"
    horizon: float = 5.0
    step: float = 1e-4
    tolerance: float | None = None
    record_every: int = 10
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    q0: tuple[float, ...] = Q0
    qd0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    plant: dict[str, float] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    thresholds: dict[str, float] = field(default_factory=dict)
    sweep: dict[str, tuple] = field(default_factory=dict)
    source: str = ""

    # -- derived ------------------------------------------------------------------------
    def target(self) -> tuple[float, float]:
        cs = self.controller
        if cs.x_d is not None:
            return tuple(cs.x_d)
        x0 = ArmModel(l=cs.l, m=cs.m, g0=cs.g0).position(self.q0)
        return (float(x0[0] + cs.target_offset[0]), float(x0[1] + cs.target_offset[1]))

    def gains(self) -> HandwritingGains:
        cs = self.controller
        model = self.arm_model()
        th = cs.theta_hat0
        theta0 = tuple(float(v) for v in (model.theta * th if isinstance(th, (int, float)) else th))
        return HandwritingGains(k=cs.k, c=cs.c, lambda_d=cs.lambda_d, x_d=self.target(), gamma=cs.gamma,
                                alpha=cs.alpha, theta_hat0=theta0)

    def arm_model(self) -> ArmModel:
        cs = self.controller
        return ArmModel(l=tuple(cs.l), m=tuple(cs.m), g0=cs.g0)

    def make_controller(self) -> Controller:
        cls = Eq5Controller if self.controller.law == "eq5" else AdaptiveController
        return cls(gains=self.gains(), model=self.arm_model(), fault=self.controller.fault)

    def start_values(self) -> dict[str, float]:
        vals = {f"q[{i + 1}]": float(v) for i, v in enumerate(self.q0)}
        vals.update({f"qd[{i + 1}]": float(v) for i, v in enumerate(self.qd0)})
        vals.update(self.plant)
        return vals

    def expand(self) -> list["Scenario"]:
        """The runs of a sweep (the scenario itself when there is none)."""
        if not self.sweep:
            return [self]
        keys = list(self.sweep)
        runs = []
        for combo in itertools.product(*(self.sweep[k] for k in keys)):
            s = replace(self, sweep={})
            label = []
            for key, val in zip(keys, combo):
                s = _set_path(s, key, val, self.source)
                label.append(f"{key.split('.')[-1]}={val:g}" if isinstance(val, (int, float)) else f"{key}={val}")
            runs.append(replace(s, name=f"{self.name}[{','.join(label)}]"))
        return runs


def _set_path(s: Scenario, key: str, val, src: str) -> Scenario:
    if key.startswith("controller."):
        sub = key.split(".", 1)[1]
        if sub not in {f.name for f in fields(ControllerSpec)}:
            raise ScenarioError(f"{src}: sweep key {key!r}: ControllerSpec has no field {sub!r}")
        return replace(s, controller=replace(s.controller, **{sub: _check_field(ControllerSpec, sub, val, src, key)}))
    if key.startswith("plant."):
        return replace(s, plant={**s.plant, key.split(".", 1)[1]: _number(val, src, key)})
    if key in {f.name for f in fields(Scenario)} - {"controller", "plant", "sweep", "bounds", "thresholds"}:
        return replace(s, **{key: _check_field(Scenario, key, val, src, key)})
    raise ScenarioError(f"{src}: unknown sweep key {key!r}")


def _number(v, src, key) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{src}: {key} must be a finite number, got {v!r}")
    return float(v)


_POSITIVE = {"horizon", "step", "tolerance", "k", "c", "gamma", "alpha", "g0"}
_NONNEG = {"lambda_d"}


def _check_field(cls, name: str, v: Any, src: str, key: str):
    """Type-check one value against the dataclass field ``name`` of ``cls``."""
    f = {f.name: f for f in fields(cls)}[name]
    typ = str(f.type)
    if typ.startswith("tuple") or name in ("x_d", "target_offset", "l", "m", "q0", "qd0"):
        if name == "theta_hat0" and not isinstance(v, list):
            return _number(v, src, key)
        if v is None and "None" in typ:
            return None
        if not isinstance(v, list):
            raise ScenarioError(f"{src}: {key} must be a list of numbers, got {v!r}")
        n = {"x_d": 2, "target_offset": 2, "l": 4, "m": 4, "q0": 4, "qd0": 4, "theta_hat0": 3}.get(name)
        if n is not None and len(v) != n:
            raise ScenarioError(f"{src}: {key} must have {n} numbers, got {len(v)}")
        vals = tuple(_number(x, src, key) for x in v)
        if name in ("l", "m") and min(vals) <= 0:
            raise ScenarioError(f"{src}: {key} must be positive")
        return vals
    if "int" in typ and "float" not in typ:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{src}: {key} must be an integer, got {v!r}")
        if name == "fmi_version" and v not in (2, 3):
            raise ScenarioError(f"{src}: {key} must be 2 or 3, got {v}")
        if name == "record_every" and v < 1:
            raise ScenarioError(f"{src}: {key} must be at least 1, got {v}")
        return v
    if "float" in typ:
        if v is None and "None" in typ:
            return None
        x = _number(v, src, key)
        if name in _POSITIVE and x <= 0:
            raise ScenarioError(f"{src}: {key} must be positive, got {v!r}")
        if name in _NONNEG and x < 0:
            raise ScenarioError(f"{src}: {key} must not be negative, got {v!r}")
        return x
    if "str" in typ:
        if not isinstance(v, str):
            raise ScenarioError(f"{src}: {key} must be a string, got {v!r}")
        if name == "law" and v not in LAWS:
            raise ScenarioError(f"{src}: {key} must be one of {', '.join(LAWS)}, got {v!r}")
        if name == "fault" and v not in FAULTS:
            raise ScenarioError(f"{src}: {key} must be one of {', '.join(FAULTS)}, got {v!r}")
        if name == "interface" and v not in ("CS", "ME"):
            raise ScenarioError(f"{src}: {key} must be 'CS' or 'ME', got {v!r}")
        return v
    return v


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    """Build a :class:`Scenario` from parsed TOML data, checking every key."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a table")
    top = {f.name for f in fields(Scenario)} - {"source", "q0", "qd0"}
    allowed = top | {"initial"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    if "name" not in data:
        raise ScenarioError(f"{source}: missing key 'name'")
    kw: dict[str, Any] = {"source": source}
    for key, val in data.items():
        if key == "controller":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [controller] must be a table")
            names = {f.name for f in fields(ControllerSpec)}
            bad = sorted(set(val) - names)
            if bad:
                raise ScenarioError(f"{source}: unknown key(s) in [controller]: {', '.join(bad)}; "
                                    f"allowed: {', '.join(sorted(names))}")
            kw["controller"] = ControllerSpec(**{k: _check_field(ControllerSpec, k, v, source, f"controller.{k}")
                                                 for k, v in val.items()})
        elif key == "initial":
            if not isinstance(val, dict) or set(val) - {"q", "qd"}:
                raise ScenarioError(f"{source}: [initial] takes only q and qd")
            if "q" in val:
                kw["q0"] = _check_field(Scenario, "q0", val["q"], source, "initial.q")
            if "qd" in val:
                kw["qd0"] = _check_field(Scenario, "qd0", val["qd"], source, "initial.qd")
        elif key in ("plant", "thresholds"):
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [{key}] must be a table")
            kw[key] = {str(k): _number(v, source, f"{key}.{k}") for k, v in val.items()}
        elif key == "bounds":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [bounds] must be a table")
            b = {}
            for k, v in val.items():
                if not isinstance(v, list) or len(v) != 2:
                    raise ScenarioError(f"{source}: bounds.{k} must be [low, high]")
                lo, hi = (_number(x, source, f"bounds.{k}") for x in v)
                if lo >= hi:
                    raise ScenarioError(f"{source}: bounds.{k}: low must be below high")
                b[str(k)] = (lo, hi)
            kw["bounds"] = b
        elif key == "sweep":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [sweep] must be a table")
            sw = {}
            for k, v in val.items():
                if not isinstance(v, list) or not v:
                    raise ScenarioError(f"{source}: sweep.{k} must be a non-empty list")
                sw[str(k)] = tuple(v)
            kw["sweep"] = sw
        else:
            kw[key] = _check_field(Scenario, key, val, source, key)
    s = Scenario(**kw)
    n = s.horizon / s.step
    if abs(n - round(n)) > 1e-6 * n:
        raise ScenarioError(f"{source}: horizon {s.horizon} is not a multiple of step {s.step}")
    for run in s.expand():          # every swept value is checked too
        pass
    return s


def load_scenario(path) -> Scenario:
    """Read and check a TOML scenario file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    return parse_scenario(data, str(path))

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
from typing import Any, ClassVar

from .controller import QD, AdaptiveController, Controller, Eq5Controller, HandwritingGains, Q
from .errors import ScenarioError
from .finger import STATES, Eq24Controller, FingerGains, FingerModel
from .kinematics import ArmModel

#: CONVENTIONS.md initial posture (pen at (0, 0.0912, 0) m, pen link vertical)
Q0 = (0.0, -1.221719190373, -1.593618307854, -0.326255155362)
LAWS = ("eq5", "adaptive")
FAULTS = ("none", "flip_damping", "drop_gravity")
#: CONVENTIONS.md finger posture: θ = 0, tip on the surface at Y = 0.005 m, ψ3 = π/2
FINGER_Q0 = (-0.28244608, 0.98468568, 0.86855672)
FINGER_LAWS = ("eq24", "eq29")
FINGER_FAULTS = ("none", "flip_damping")


@dataclass(frozen=True)
class ControllerSpec:
    """Controller of the handwriting robot: eq (5) or the adaptive law (36), (37)."""

    SIZES: ClassVar[dict] = {"x_d": 2, "target_offset": 2, "l": 4, "m": 4, "theta_hat0": 3}
    LAWS: ClassVar[tuple] = LAWS
    FAULTS: ClassVar[tuple] = FAULTS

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


class _ScenarioBase:
    """What the scenarios of both systems share: sweeps and the joint start values."""

    def _joint_start_values(self) -> dict[str, float]:
        vals = {f"q[{i + 1}]": float(v) for i, v in enumerate(self.q0)}
        vals.update({f"qd[{i + 1}]": float(v) for i, v in enumerate(self.qd0)})
        return vals

    def expand(self) -> list:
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


@dataclass(frozen=True)
class Scenario(_ScenarioBase):
    """One closed-loop run of the handwriting robot (or, with ``sweep``, a family of runs)."""

    SIZES: ClassVar[dict] = {"q0": 4, "qd0": 4}
    INITIAL: ClassVar[dict] = {"q": "q0", "qd": "qd0"}
    system: ClassVar[str] = "handwriting"

    name: str
    model: str = "HandwritingRobot"
    description: str = ""
    #: a plant FMU exported by another tool, used instead of building ``model`` (path relative
    #: to the scenario file); its variables must carry the model's names
    fmu: str = ""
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
        vals = self._joint_start_values()
        vals.update(self.plant)
        return vals

    def state_names(self) -> tuple[str, ...]:
        return Q + QD

    def validate(self) -> None:
        """Raise :class:`ScenarioError` when the run cannot be meaningful (nothing to check here)."""


@dataclass(frozen=True)
class FingerControllerSpec:
    """Controller of the finger: eq (24), or eq (29) (the same with β = 0)."""

    SIZES: ClassVar[dict] = {"l": 3}
    LAWS: ClassVar[tuple] = FINGER_LAWS
    FAULTS: ClassVar[tuple] = FINGER_FAULTS

    law: str = "eq24"
    c: float = 0.005
    f_d: float = 0.5
    beta: float = 0.5
    theta_d: float = 0.2
    #: nominal model of the controller (CONVENTIONS.md unless given)
    l: tuple[float, float, float] = FingerModel.l
    r: float = FingerModel.r
    #: deliberate fault for self-tests of the checks: "none", "flip_damping"
    fault: str = "none"


@dataclass(frozen=True)
class FingerScenario(_ScenarioBase):
    """One closed-loop run of the finger and the pivoted object (Section 3).

    The plant's c0 (eq 18) is set from the initial state so that R = 0 at t = 0, unless the
    ``[plant]`` table gives it.
    """

    SIZES: ClassVar[dict] = {"q0": 3, "qd0": 3}
    INITIAL: ClassVar[dict] = {"q": "q0", "qd": "qd0", "theta": "theta0", "thetad": "thetad0"}
    system: ClassVar[str] = "finger"

    name: str
    model: str = "FingerObject"
    description: str = ""
    #: a plant FMU exported by another tool, used instead of building ``model`` (path relative
    #: to the scenario file); its variables must carry the model's names
    fmu: str = ""
    fmi_version: int = 2
    interface: str = "CS"
    horizon: float = 60.0
    step: float = 1e-3
    tolerance: float | None = None
    record_every: int = 10
    controller: FingerControllerSpec = field(default_factory=FingerControllerSpec)
    q0: tuple[float, ...] = FINGER_Q0
    qd0: tuple[float, ...] = (0.0, 0.0, 0.0)
    theta0: float = 0.0
    thetad0: float = 0.0
    plant: dict[str, float] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    thresholds: dict[str, float] = field(default_factory=dict)
    sweep: dict[str, tuple] = field(default_factory=dict)
    source: str = ""

    def gains(self) -> FingerGains:
        cs = self.controller
        return FingerGains(c=cs.c, f_d=cs.f_d, beta=0.0 if cs.law == "eq29" else cs.beta, theta_d=cs.theta_d)

    def controller_model(self) -> FingerModel:
        return FingerModel(l=tuple(self.controller.l), r=self.controller.r)

    def plant_model(self) -> FingerModel:
        """The plant's geometry (FMU defaults = CONVENTIONS.md, overridden by ``[plant]``)."""
        p, d = self.plant, FingerModel()
        return FingerModel(l=tuple(p.get(f"l{i}", d.l[i - 1]) for i in (1, 2, 3)), r=p.get("r", d.r),
                           l_obj=p.get("l", d.l_obj), O_m=(p.get("xm", d.O_m[0]), p.get("ym", d.O_m[1])))

    def make_controller(self) -> Controller:
        return Eq24Controller(gains=self.gains(), model=self.controller_model(), fault=self.controller.fault)

    def start_values(self) -> dict[str, float]:
        vals = self._joint_start_values()
        vals.update({"theta": float(self.theta0), "thetad": float(self.thetad0),
                     "c0": self.plant_model().rolling_constant(self.q0, self.theta0)})   # R(0) = 0, eq (18)
        vals.update(self.plant)
        return vals

    def state_names(self) -> tuple[str, ...]:
        return STATES

    def validate(self) -> None:
        """The initial state must put the tip on the surface: |Q(q0, θ0)| ≤ 1e-6 m (eq 15)."""
        Qv, _, _ = self.plant_model().contact(self.q0, self.theta0)
        if not abs(Qv) <= 1e-6:
            raise ScenarioError(f"{self.source}: {self.name}: the initial state is not on the contact: "
                                f"Q(q0, theta0) = {Qv:.3g} m (eq 15 needs Q = 0)")


#: scenario class of each plant model
SYSTEMS = {"HandwritingRobot": Scenario, "FingerObject": FingerScenario}


def _set_path(s: Scenario, key: str, val, src: str) -> Scenario:
    if key.startswith("controller."):
        sub = key.split(".", 1)[1]
        ccls = type(s.controller)
        if sub not in {f.name for f in fields(ccls)}:
            raise ScenarioError(f"{src}: sweep key {key!r}: {ccls.__name__} has no field {sub!r}")
        return replace(s, controller=replace(s.controller, **{sub: _check_field(ccls, sub, val, src, key)}))
    if key.startswith("plant."):
        return replace(s, plant={**s.plant, key.split(".", 1)[1]: _number(val, src, key)})
    if key in {f.name for f in fields(type(s))} - {"controller", "plant", "sweep", "bounds", "thresholds"}:
        return replace(s, **{key: _check_field(type(s), key, val, src, key)})
    raise ScenarioError(f"{src}: unknown sweep key {key!r}")


def _number(v, src, key) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{src}: {key} must be a finite number, got {v!r}")
    return float(v)


_POSITIVE = {"horizon", "step", "tolerance", "k", "c", "gamma", "alpha", "g0", "f_d", "r"}
_NONNEG = {"lambda_d", "beta"}


def _check_field(cls, name: str, v: Any, src: str, key: str):
    """Type-check one value against the dataclass field ``name`` of ``cls``."""
    f = fields_by_name(cls)[name]
    typ = str(f.type)
    sizes = getattr(cls, "SIZES", {})
    if typ.startswith("tuple") or name in sizes:
        if name == "theta_hat0" and not isinstance(v, list):
            return _number(v, src, key)
        if v is None and "None" in typ:
            return None
        if not isinstance(v, list):
            raise ScenarioError(f"{src}: {key} must be a list of numbers, got {v!r}")
        n = sizes.get(name)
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
        if name == "law" and v not in cls.LAWS:
            raise ScenarioError(f"{src}: {key} must be one of {', '.join(cls.LAWS)}, got {v!r}")
        if name == "fault" and v not in cls.FAULTS:
            raise ScenarioError(f"{src}: {key} must be one of {', '.join(cls.FAULTS)}, got {v!r}")
        if name == "interface" and v not in ("CS", "ME"):
            raise ScenarioError(f"{src}: {key} must be 'CS' or 'ME', got {v!r}")
        return v
    return v


def fields_by_name(cls) -> dict:
    return {f.name: f for f in fields(cls)}


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    """Build a :class:`Scenario` from parsed TOML data, checking every key."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a table")
    if "name" not in data:
        raise ScenarioError(f"{source}: missing key 'name'")
    model = data.get("model", "HandwritingRobot")
    if not isinstance(model, str) or model not in SYSTEMS:
        import difflib

        close = difflib.get_close_matches(str(model), list(SYSTEMS), n=3, cutoff=0.5)
        raise ScenarioError(f"{source}: model: unknown model {model!r}; known: {', '.join(sorted(SYSTEMS))}"
                            + (f" (closest: {', '.join(close)})" if close else ""))
    cls = SYSTEMS[model]
    ccls = fields_by_name(cls)["controller"].default_factory
    top = {f.name for f in fields(cls)} - {"source"} - set(cls.INITIAL.values())
    allowed = top | {"initial"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    kw: dict[str, Any] = {"source": source}
    for key, val in data.items():
        if key == "controller":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [controller] must be a table")
            names = {f.name for f in fields(ccls)}
            bad = sorted(set(val) - names)
            if bad:
                raise ScenarioError(f"{source}: unknown key(s) in [controller]: {', '.join(bad)}; "
                                    f"allowed: {', '.join(sorted(names))}")
            kw["controller"] = ccls(**{k: _check_field(ccls, k, v, source, f"controller.{k}") for k, v in val.items()})
        elif key == "initial":
            if not isinstance(val, dict) or set(val) - set(cls.INITIAL):
                raise ScenarioError(f"{source}: [initial] takes only {', '.join(cls.INITIAL)}")
            for k, v in val.items():
                kw[cls.INITIAL[k]] = _check_field(cls, cls.INITIAL[k], v, source, f"initial.{k}")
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
            kw[key] = _check_field(cls, key, val, source, key)
    if kw.get("fmu"):
        f = Path(kw["fmu"])
        kw["fmu"] = str(f if f.is_absolute() or source.startswith("<") else Path(source).parent / f)
    s = cls(**kw)
    n = s.horizon / s.step
    if abs(n - round(n)) > 1e-6 * n:
        raise ScenarioError(f"{source}: horizon {s.horizon} is not a multiple of step {s.step}")
    for run in s.expand():          # every swept value is checked too
        run.validate()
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

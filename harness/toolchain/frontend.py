"""Modelica front ends: turn a ``.mo`` file into a flat model of CasADi symbols.

The bench needs from a front end only a :class:`FlatModel`: scalar variables with their
metadata and the implicit residual ``0 = F(t, x, der(x), z, u, p)``. The one front end
shipped is :class:`PymocaFrontend` (pymoca parses and flattens, CasADi holds the
expressions). Another compiler, e.g. OpenModelica's ``omc``, can be added by
subclassing :class:`ModelicaFrontend` and registering it in :data:`FRONTENDS`.
"""
from __future__ import annotations

import abc
import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import casadi as ca

from harness.base.errors import ModelicaSyntaxError, UnsupportedConstructError

#: Kinds of scalar variables in a :class:`FlatModel`.
KINDS = ("parameter", "calculated_parameter", "state", "input", "algebraic")


__all__ = ["KINDS", "Variable", "FlatModel", "ModelicaFrontend", "read_source", "PymocaFrontend", "FRONTENDS",
           "get_frontend"]


@dataclass(frozen=True)
class Variable:
    """One scalar model variable with the metadata of its Modelica declaration."""

    name: str  #: scalar name, array elements as ``q[1]``
    kind: str  #: one of :data:`KINDS`
    unit: str = ""
    description: str = ""
    start: float | None = None  #: start value (parameters: their value)
    nominal: float | None = None
    is_output: bool = False  #: declared with the ``output`` prefix
    protected: bool = False


@dataclass(frozen=True)
class FlatModel:
    """A flattened model: scalar variables and the implicit DAE residual.

    The residual ``residual(t, x, dx, z, u, p)`` is an SX column whose zero set defines
    the model; ``calculated`` gives every calculated parameter as an expression of the
    free parameters ``p``.
    """

    name: str
    description: str
    source: Path
    source_hash: str
    t: ca.SX
    x: ca.SX
    dx: ca.SX
    z: ca.SX
    u: ca.SX
    p: ca.SX
    residual: ca.SX
    calculated: ca.SX
    states: tuple[Variable, ...]
    algebraics: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    calculated_parameters: tuple[Variable, ...]
    experiment: dict[str, float] = field(default_factory=dict)
    documentation: str = ""


class ModelicaFrontend(abc.ABC):
    """Interface of a Modelica compiler front end."""

    #: short name used on the command line
    name: str = ""

    @abc.abstractmethod
    def flatten(self, path: Path, model_name: str | None = None) -> FlatModel:
        """Parse and flatten ``path``; the model defaults to the file's stem."""

    @abc.abstractmethod
    def version(self) -> str:
        """Version string written into ``generationTool``."""


def _install_casadi_compat() -> None:
    # pymoca 0.12 calls MX.__div__, which CasADi 3.8 no longer defines.
    if not hasattr(ca.MX, "__div__"):
        setattr(ca.MX, "__div__", ca.MX.__truediv__)


def _scalar_names(base: str, shape: tuple[int, int]) -> list[str]:
    n = shape[0] * shape[1]
    if n == 1:
        return [base]
    if shape[1] == 1 or shape[0] == 1:
        return [f"{base}[{i + 1}]" for i in range(n)]
    # column-major, as CasADi stores it
    return [f"{base}[{i + 1},{j + 1}]" for j in range(shape[1]) for i in range(shape[0])]


def _as_list(value: Any, n: int) -> list[float | None]:
    if value is None:
        return [None] * n
    if isinstance(value, (ca.MX, ca.SX, ca.DM)):
        if isinstance(value, ca.DM) or value.is_constant():
            arr: list[float | None] = [float(v) for v in ca.DM(cast(Any, value)).full().ravel(order="F")]
            return arr if len(arr) == n else arr * n
        return [None] * n
    if isinstance(value, (list, tuple)):
        flat: list[Any] = []
        for v in value:
            flat.extend(v if isinstance(v, (list, tuple)) else [v])
        out: list[float | None] = []
        for v in flat:
            try:
                out.append(float(v))
            except (TypeError, ValueError):
                out.append(None)
        return out if len(out) == n else (out * n)[:n]
    try:
        return [float(value)] * n
    except (TypeError, ValueError):
        return [None] * n


def _annotation_values(node: Any, wanted: str) -> dict[str, Any]:
    """Values of the modifications of annotation ``wanted`` (e.g. ``experiment``)."""
    out: dict[str, Any] = {}
    if node is None:
        return out
    for arg in getattr(node, "arguments", []) or []:
        val = getattr(arg, "value", None)
        comp = getattr(val, "component", None)
        if comp is None or getattr(comp, "name", None) != wanted:
            continue
        for mod in getattr(val, "modifications", []) or []:
            for inner in getattr(mod, "arguments", []) or []:
                ival = getattr(inner, "value", None)
                icomp = getattr(ival, "component", None)
                mods = getattr(ival, "modifications", []) or []
                if icomp is None or not mods:
                    continue
                v = getattr(mods[0], "value", None)
                v = getattr(v, "value", v)
                out[icomp.name] = v
    return out


def read_source(path: Path) -> str:
    """The text of a ``.mo`` file; bytes that are not UTF-8 are a syntax error at their position."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        head = data[:exc.start]
        line = head.count(b"\n") + 1
        col = exc.start - (head.rfind(b"\n") + 1) + 1
        raise ModelicaSyntaxError(f"not UTF-8 text (byte 0x{data[exc.start]:02x}); a Modelica file is text",
                                  str(path), line, col) from None


class PymocaFrontend(ModelicaFrontend):
    """Front end based on pymoca's parser and CasADi backend."""

    name = "pymoca"

    def version(self) -> str:
        import pymoca

        return f"pymoca {getattr(pymoca, '__version__', '?')}, CasADi {getattr(ca, '__version__', '?')}"

    def parse(self, path: Path):
        """Parse ``path`` and return pymoca's tree; syntax errors name file, line, column."""
        import pymoca.parser

        text = read_source(path)
        try:
            return pymoca.parser.parse(text)
        except SyntaxError as exc:  # pymoca.parser.ModelicaSyntaxError subclasses it
            lineno = exc.lineno or 0
            col = exc.offset or 0
            msg = exc.msg if hasattr(exc, "msg") else str(exc)
            line = text.splitlines()[lineno - 1] if 0 < lineno <= len(text.splitlines()) else ""
            raise ModelicaSyntaxError(msg, str(path), lineno, col, line) from None
        except Exception as exc:  # antlr or pymoca failures that are not syntax errors
            raise UnsupportedConstructError(
                f"{path}: pymoca could not parse this file ({type(exc).__name__}: {exc})") from None

    def flatten(self, path: Path, model_name: str | None = None) -> FlatModel:
        _install_casadi_compat()
        import pymoca.backends.casadi.generator as gen

        path = Path(path)
        text = read_source(path)
        model_name = model_name or path.stem
        tree = self.parse(path)
        if model_name not in tree.classes:
            found = ", ".join(sorted(tree.classes)) or "none"
            raise UnsupportedConstructError(
                f"{path}: no class named {model_name!r} (the file defines: {found}); "
                "the model must be named like its file")
        cls = tree.classes[model_name]
        _reject_unsupported(path, text)
        try:
            m = gen.generate(tree, model_name)
        except Exception as exc:
            raise UnsupportedConstructError(
                f"{path}: pymoca cannot translate model {model_name!r}: "
                f"{type(exc).__name__}: {exc}") from None

        comments = {name: getattr(sym, "comment", "") or "" for name, sym in cls.symbols.items()}
        visibility = {name: str(getattr(sym, "visibility", "")) for name, sym in cls.symbols.items()}
        outputs = set(m.outputs)

        def scalars(var, kind):
            base = var.symbol.name()
            shape = var.symbol.shape
            names = _scalar_names(base, shape)
            starts = _as_list(var.value if kind == "parameter" else var.start, len(names))
            noms = _as_list(getattr(var, "nominal", None), len(names))
            unit = getattr(var, "unit", "")
            unit = unit if isinstance(unit, str) else ""
            return [Variable(name=n, kind=kind, unit=unit, description=comments.get(base, ""),
                             start=s, nominal=nm if nm not in (None, 0.0) else None,
                             is_output=base in outputs,
                             protected="protected" in visibility.get(base, ""))
                    for n, s, nm in zip(names, starts, noms)]

        # split parameters into free ones (numeric value) and calculated ones (expressions)
        free_p: list[Any] = []
        calc_p: list[Any] = []
        for var in m.parameters:
            (calc_p if isinstance(var.value, ca.MX) and not var.value.is_constant() else free_p).append(var)
        for var in list(m.constants):
            free_p.append(var)

        def mx_list(vars_):
            return [v.symbol for v in vars_]

        groups = {
            "x": m.states, "dx": m.der_states, "z": m.alg_states, "u": m.inputs,
            "p": free_p, "cp": calc_p,
        }
        sx: dict[str, list[ca.SX]] = {}
        meta: dict[str, list[Variable]] = {}
        for key, vars_ in groups.items():
            sx[key], meta[key] = [], []
            kind = {"x": "state", "dx": "state", "z": "algebraic", "u": "input",
                    "p": "parameter", "cp": "calculated_parameter"}[key]
            for var in vars_:
                vs = scalars(var, kind)
                if key == "dx":
                    states = meta["x"][len(meta["dx"]):len(meta["dx"]) + len(vs)]
                    vs = [Variable(name=f"der({s.name})", kind="derivative",
                                   description=f"Time derivative of {s.name}") for s in states]
                elif key == "cp":
                    vs = [Variable(**{**v.__dict__, "start": None}) for v in vs]
                meta[key].extend(vs)
                sx[key].append(ca.SX.sym(var.symbol.name(), *var.symbol.shape))
        t_sx = ca.SX.sym("time")

        eqs = [ca.vec(e) for e in m.equations]
        if not eqs:
            raise UnsupportedConstructError(f"{path}: model {model_name!r} has no equations")
        residual_mx = ca.vertcat(*eqs)
        cp_values_mx = [ca.vec(ca.MX(v.value)) for v in calc_p]
        inputs_mx = [m.time] + sum((mx_list(groups[k]) for k in ("x", "dx", "z", "u", "p", "cp")), [])
        inputs_sx = [t_sx] + sum((sx[k] for k in ("x", "dx", "z", "u", "p", "cp")), [])
        try:
            f_outputs = [residual_mx] + [ca.vertcat(*cp_values_mx) if cp_values_mx else ca.MX(0, 1)]
            f = ca.Function("F", inputs_mx, f_outputs,
                            {"allow_free": True} if hasattr(ca.Function, "has_free") else {})
            if f.has_free():
                free = ", ".join(str(s) for s in f.free_mx())
                raise UnsupportedConstructError(
                    f"{path}: equations refer to symbols that are not variables: {free}")
            fsx = f.expand()
        except UnsupportedConstructError:
            raise
        except Exception as exc:
            raise UnsupportedConstructError(
                f"{path}: cannot convert the equations of {model_name!r} to scalar form: {exc}") from None
        res, cpv = fsx(*inputs_sx)
        flat = {k: ca.vertcat(*[ca.vec(s) for s in v]) if v else ca.SX(0, 1) for k, v in sx.items()}

        # calculated parameters may depend on each other: substitute until only p remains
        cp_expr = cpv
        for _ in range(len(meta["cp"]) + 1):
            if flat["cp"].numel() == 0 or not ca.depends_on(cp_expr, flat["cp"]):
                break
            cp_expr = ca.substitute(cp_expr, flat["cp"], cp_expr)
        else:
            raise UnsupportedConstructError(f"{path}: calculated parameters depend on each other in a cycle")
        if flat["cp"].numel():
            res = ca.substitute(res, flat["cp"], cp_expr)

        # scalar SX symbols named like the FMI variables
        def named(key):
            return ca.vertcat(*[ca.SX.sym(v.name) for v in meta[key]]) if meta[key] else ca.SX(0, 1)

        new = {k: named(k) for k in ("x", "dx", "z", "u", "p")}
        old = ca.vertcat(*[flat[k] for k in ("x", "dx", "z", "u", "p")])
        repl = ca.vertcat(*[new[k] for k in ("x", "dx", "z", "u", "p")])
        res = ca.substitute(res, old, repl)
        cp_expr = ca.substitute(cp_expr, old, repl) if cp_expr.numel() else cp_expr

        ann = getattr(cls, "annotation", None)
        experiment = {k: float(v) for k, v in _annotation_values(ann, "experiment").items()
                      if isinstance(v, (int, float))}
        doc = _annotation_values(ann, "Documentation")
        return FlatModel(
            name=model_name,
            description=(cls.comment or "").strip(),
            source=path,
            source_hash=hashlib.sha256(text.encode("utf-8")).hexdigest(),
            t=t_sx, x=new["x"], dx=new["dx"], z=new["z"], u=new["u"], p=new["p"],
            residual=res, calculated=cp_expr,
            states=tuple(meta["x"]), algebraics=tuple(meta["z"]), inputs=tuple(meta["u"]),
            parameters=tuple(meta["p"]), calculated_parameters=tuple(meta["cp"]),
            experiment=experiment,
            documentation=str(doc.get("info", "")),
        )


_UNSUPPORTED = [
    (re.compile(r"^\s*when\b"), "when-equations (discrete events)"),
    (re.compile(r"\breinit\s*\("), "reinit() (state events)"),
    (re.compile(r"^\s*algorithm\b"), "algorithm sections"),
    (re.compile(r"\bdelay\s*\("), "delay()"),
    (re.compile(r"\bdiscrete\s+Real\b"), "discrete variables"),
]


def _reject_unsupported(path: Path, text: str) -> None:
    """Constructs the FMU runtime cannot honour are refused with file and line."""
    in_string = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        code = line.split("//", 1)[0]
        if code.count('"') % 2:
            in_string = not in_string
            continue
        if in_string:
            continue
        code = re.sub(r'"[^"]*"', '""', code)
        for pattern, what in _UNSUPPORTED:
            mt = pattern.search(code)
            if mt:
                raise UnsupportedConstructError(
                    f"{path}:{lineno}:{mt.start() + 1}: unsupported construct: {what}; "
                    "the bench's FMU runtime handles continuous-time models without events")


FRONTENDS: dict[str, type[ModelicaFrontend]] = {PymocaFrontend.name: PymocaFrontend}


def get_frontend(name: str = "pymoca") -> ModelicaFrontend:
    """Return an instance of the front end registered as ``name``."""
    try:
        return FRONTENDS[name]()
    except KeyError:
        raise UnsupportedConstructError(
            f"unknown Modelica front end {name!r}; available: {', '.join(FRONTENDS)}") from None

"""``modelDescription.xml`` for FMI 2.0 and FMI 3.0 from an explicit model."""
from __future__ import annotations

import xml.etree.ElementTree as ET

from harness.fmi.units import base_unit_attributes
from harness.toolchain.codegen import Layout, dependencies, initial_dependencies, layout_of, variables
from harness.toolchain.symbolic import ExplicitModel

__all__ = ["model_description", "build_description"]


def _fmt(v: float) -> str:
    return repr(float(v))


def _units_element(units: set[str]) -> ET.Element | None:
    if not units:
        return None
    ud = ET.Element("UnitDefinitions")
    for u in sorted(units):
        ET.SubElement(ET.SubElement(ud, "Unit", name=u), "BaseUnit", base_unit_attributes(u))
    return ud


def _derivative_unit(unit: str) -> str:
    """Unit of the time derivative, written the way Modelica writes it."""
    if not unit:
        return ""
    for known, der in (("rad", "rad/s"), ("rad/s", "rad/s2"), ("m", "m/s"), ("m/s", "m/s2")):
        if unit == known:
            return der
    num, _, den = unit.partition("/")
    return f"{num}/{den}.s" if den else f"{num}/s"


def _attrs(em: ExplicitModel, vr: int, v, kind: str, lay: Layout):
    """Common attributes and the unit of one variable."""
    if kind == "parameter":
        a = dict(causality="parameter", variability="fixed", initial="exact")
        unit, start = v.unit, v.start
        desc = v.description
        name = v.name
    elif kind == "calculated_parameter":
        a = dict(causality="calculatedParameter", variability="fixed", initial="calculated")
        unit, start, desc, name = v.unit, None, v.description, v.name
    elif kind == "state":
        a = dict(causality="output" if v.is_output else "local", variability="continuous", initial="exact")
        unit, start, desc, name = v.unit, v.start or 0.0, v.description, v.name
    elif kind == "derivative":
        a = dict(causality="local", variability="continuous", initial="calculated")
        unit, start, name = _derivative_unit(v.unit), None, f"der({v.name})"
        desc = f"Time derivative of {v.name}"
    elif kind == "input":
        a = dict(causality="input", variability="continuous")
        unit, start, desc, name = v.unit, v.start or 0.0, v.description, v.name
    else:
        a = dict(causality="output" if v.is_output else "local", variability="continuous", initial="calculated")
        unit, start, desc, name = v.unit, None, v.description, v.name
    return name, desc, unit, start, a


def model_description(em: ExplicitModel, fmi_version: int, token: str, tool: str,
                      source_files: list[str], model_exchange: bool = True) -> bytes:
    """Return the ``modelDescription.xml`` of the FMU as bytes (UTF-8).

    Co-Simulation always; Model Exchange too unless ``model_exchange`` is false (a sampled
    controller with discrete states, which only a communication step advances).
    """
    f = em.flat
    lay = layout_of(em)
    exp = f.experiment
    dx_deps, z_deps = dependencies(em)
    known_vr = [lay.off_x + i for i in range(lay.n_x)] + [lay.off_u + i for i in range(lay.n_u)]
    init_dx, init_z, init_cp = initial_dependencies(em)
    known_init_vr = known_vr + [lay.off_p + i for i in range(lay.n_p)]
    records = []
    units: set[str] = {"s"} if fmi_version == 3 else set()
    for vr, v, kind in variables(em):
        name, desc, unit, start, a = _attrs(em, vr, v, kind, lay)
        if unit:
            units.add(unit)
        records.append((vr, name, desc, unit, start, a, kind))

    root = ET.Element("fmiModelDescription")
    root.set("fmiVersion", "2.0" if fmi_version == 2 else "3.0")
    root.set("modelName", f.name)
    root.set("guid" if fmi_version == 2 else "instantiationToken", token)
    if f.description:
        root.set("description", f.description)
    root.set("generationTool", tool)
    root.set("variableNamingConvention", "structured")
    if fmi_version == 2:
        root.set("numberOfEventIndicators", "0")
        me = [ET.SubElement(root, "ModelExchange", modelIdentifier=f.name,
                            canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                            providesDirectionalDerivative="true")] if model_exchange else []
        cs = ET.SubElement(root, "CoSimulation", modelIdentifier=f.name,
                           canHandleVariableCommunicationStepSize="true",
                           canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                           providesDirectionalDerivative="true")
        for parent in (*me, cs):
            sf = ET.SubElement(parent, "SourceFiles")
            for s in source_files:
                if s.endswith(".c"):
                    ET.SubElement(sf, "File", name=s)
    else:
        if model_exchange:
            ET.SubElement(root, "ModelExchange", modelIdentifier=f.name, canGetAndSetFMUState="true",
                          canSerializeFMUState="true", providesDirectionalDerivatives="true")
        ET.SubElement(root, "CoSimulation", modelIdentifier=f.name,
                      canHandleVariableCommunicationStepSize="true", canGetAndSetFMUState="true",
                      canSerializeFMUState="true", providesDirectionalDerivatives="true")
    ud = _units_element(units)
    if ud is not None:
        root.append(ud)
    de = {"startTime": exp.get("StartTime"), "stopTime": exp.get("StopTime"),
          "tolerance": exp.get("Tolerance"), "stepSize": exp.get("Interval")}
    if any(v is not None for v in de.values()):
        ET.SubElement(root, "DefaultExperiment", {k: _fmt(v) for k, v in de.items() if v is not None})

    mv = ET.SubElement(root, "ModelVariables")
    if fmi_version == 3:
        ET.SubElement(mv, "Float64", name="time", valueReference=str(lay.n_vars),
                      description="Simulation time", causality="independent",
                      variability="continuous", unit="s")
    index_of = {}
    for pos, (vr, name, desc, unit, start, a, kind) in enumerate(records, start=1):
        index_of[vr] = pos
        if fmi_version == 2:
            sv = ET.SubElement(mv, "ScalarVariable", name=name, valueReference=str(vr))
            if desc:
                sv.set("description", desc)
            for k, val in a.items():
                sv.set(k, val)
            real = ET.SubElement(sv, "Real")
            if kind == "derivative":
                real.set("derivative", str(index_of[lay.off_x + (vr - lay.off_dx)]))
            if unit:
                real.set("unit", unit)
            if start is not None:
                real.set("start", _fmt(start))
        else:
            el = ET.SubElement(mv, "Float64", name=name, valueReference=str(vr))
            if desc:
                el.set("description", desc)
            for k, val in a.items():
                el.set(k, val)
            if unit:
                el.set("unit", unit)
            if start is not None:
                el.set("start", _fmt(start))
            if kind == "derivative":
                el.set("derivative", str(lay.off_x + (vr - lay.off_dx)))

    def deps_of(vr: int) -> list[int]:
        if lay.off_x <= vr < lay.off_x + lay.n_x:
            return [vr]
        if lay.off_dx <= vr < lay.off_dx + lay.n_x:
            return [known_vr[c] for c in dx_deps[vr - lay.off_dx]]
        if lay.off_z <= vr < lay.off_z + lay.n_z:
            return [known_vr[c] for c in z_deps[vr - lay.off_z]]
        return []

    def initial_deps_of(vr: int) -> list[int]:
        """The knowns of initialisation (states, inputs, parameters) ``vr`` depends on."""
        for off, n, rows in ((lay.off_dx, lay.n_x, init_dx), (lay.off_z, lay.n_z, init_z),
                             (lay.off_cp, lay.n_cp, init_cp)):
            if off <= vr < off + n:
                return [known_init_vr[c] for c in rows[vr - off]]
        return deps_of(vr)

    outputs = [r for r in records if r[5]["causality"] == "output"]
    derivs = [r for r in records if r[6] == "derivative"]
    initial = [r for r in records if r[5].get("initial") == "calculated"
               and (r[5]["causality"] in ("output", "calculatedParameter") or r[6] == "derivative")]
    ms = ET.SubElement(root, "ModelStructure")
    if fmi_version == 2:
        def ref(r):
            return str(index_of[r[0]])

        groups = (("Outputs", outputs, deps_of), ("Derivatives", derivs, deps_of),
                  ("InitialUnknowns", initial, initial_deps_of))
        for tag, recs, deps in groups:
            if not recs:
                continue
            g = ET.SubElement(ms, tag)
            for r in sorted(recs, key=lambda r: index_of[r[0]]):
                u = ET.SubElement(g, "Unknown", index=ref(r))
                u.set("dependencies", " ".join(str(i) for i in sorted(index_of[d] for d in deps(r[0]))))
    else:
        for r in outputs:
            ET.SubElement(ms, "Output", valueReference=str(r[0]),
                          dependencies=" ".join(str(d) for d in deps_of(r[0])))
        for r in derivs:
            ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(r[0]),
                          dependencies=" ".join(str(d) for d in deps_of(r[0])))
        for r in initial:
            ET.SubElement(ms, "InitialUnknown", valueReference=str(r[0]),
                          dependencies=" ".join(str(d) for d in initial_deps_of(r[0])))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def build_description(model: str, sources: list[str]) -> bytes:
    """FMI 3.0 ``sources/buildDescription.xml``."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model)
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for s in sources:
        if s.endswith(".c"):
            ET.SubElement(sfs, "SourceFile", name=s)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"

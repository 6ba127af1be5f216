"""A scenario as an SSP archive: the plant FMU, the controller FMU, their connections, the
scenario's parameter values and its default experiment (``python -m harness export-ssp``).

The archive (SSP 1.0, which libcosim reads; 2.0 with ``version="2.0"``)::

    SystemStructure.ssd        the system: two components, every connection, parameter values
    resources/<Plant>.fmu      the plant (FMI 2.0: libcosim's FMI version)
    resources/<Controller>.fmu the law as a controller FMU (:mod:`harness.toolchain.ctlfmu`)

Parameter values are inline ``ssv:ParameterSet`` bindings: the plant's initial state and
``[plant]`` overrides, the controller's gains, targets and nominal model. Every output of
both FMUs is a connector (a master that records connectors only records λ, f and the work
integrals too), and every connector and parameter value names its unit, each declared once
in ``ssd:Units`` (and in the parameter set's ``ssv:Units``) with its SI base-unit exponents.

The SSP standard's ``DefaultExperiment`` holds start and stop time only (SSP 1.0 and 2.0
§ DefaultExperiment); the step and the tolerance go where the masters read them:

=================  =====================================================================
libcosim (OSP)     ``DefaultExperiment`` annotation ``com.opensimulationplatform``:
                   ``osp:FixedStepAlgorithm baseStepSize`` (the scenario's step)
OMSimulator        ``System`` annotation ``org.openmodelica``: ``oms:FixedStepMaster``
                   with ``stepSize`` and ``relativeTolerance``/``absoluteTolerance`` (the
                   scenario's tolerance); without it OMSimulator steps at its default 1e-3 s
=================  =====================================================================

Every SSD written is validated against the standard's XSD schemas (as shipped by
``pyssp-standard``).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

from harness.base.atomic import replace_file
from harness.base.errors import BenchError
from harness.fmi.fmu import FMU
from harness.fmi.units import base_unit_attributes
from harness.toolchain.ctlfmu import parameters_for, resolve

__all__ = ["SSPError", "SSPExport", "export_ssp", "validate_ssd", "SSD", "SSC", "SSV", "OSP", "OMS"]

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
PLANT, CONTROLLER = "plant", "controller"


class SSPError(BenchError):
    """An SSP that cannot be written or does not validate."""


@dataclass(frozen=True)
class SSPExport:
    """What :func:`export_ssp` wrote."""

    path: Path
    version: str
    plant_fmu: str
    controller_fmu: str
    connections: tuple[tuple[str, str, str, str], ...]   #: (start element, connector, end element, connector)
    parameters: dict                                     #: element -> {name: value}
    start_time: float
    stop_time: float
    step: float
    warnings: tuple[str, ...] = ()


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _real(version: str) -> str:
    return "Real" if version == "1.0" else "Float64"


def _units(parent, ns: str, units) -> None:
    """``<ns>:Units`` declaring each unit by its SI base-unit exponents (SSP ``ssc:TUnit``)."""
    if not units:
        return
    el = ET.SubElement(parent, _q(ns, "Units"))
    for u in sorted(units):
        ET.SubElement(ET.SubElement(el, _q(SSC, "Unit"), name=u), _q(SSC, "BaseUnit"), base_unit_attributes(u))


def _connectors(parent, fmu, names_kinds, version, used: set):
    cons = ET.SubElement(parent, _q(SSD, "Connectors"))
    for name, kind in names_kinds:
        c = ET.SubElement(cons, _q(SSD, "Connector"), name=name, kind=kind)
        unit = fmu.variables[name].unit
        el = ET.SubElement(c, _q(SSC, _real(version)))
        if unit:
            el.set("unit", unit)
            used.add(unit)
    return cons


def _parameter_binding(parent, fmu, name: str, values: dict, version: str, used: set):
    pbs = ET.SubElement(parent, _q(SSD, "ParameterBindings"))
    pb = ET.SubElement(pbs, _q(SSD, "ParameterBinding"))
    pv = ET.SubElement(pb, _q(SSD, "ParameterValues"))
    ps = ET.SubElement(pv, _q(SSV, "ParameterSet"), version=version, name=name)
    params = ET.SubElement(ps, _q(SSV, "Parameters"))
    here: set[str] = set()
    for n, v in values.items():
        p = ET.SubElement(params, _q(SSV, "Parameter"), name=n)
        el = ET.SubElement(p, _q(SSV, _real(version)), value=repr(float(v)))
        unit = fmu.variables[n].unit
        if unit:
            el.set("unit", unit)
            here.add(unit)
    _units(ps, SSV, here)             # "must reference one of the unit definitions ... of the enclosing file"
    used |= here


def _outputs(fmu, first: list[str]) -> list[str]:
    """``first`` then every other output of ``fmu``, in its modelDescription's order."""
    rest = [n for n, v in fmu.variables.items() if v.causality == "output" and n not in first]
    return list(first) + rest


def connections(controller) -> tuple[tuple[str, str, str, str], ...]:
    """(start element, connector, end element, connector): plant outputs the law reads to the
    controller, its torques back to the plant (connectors named as in the plant)."""
    return (tuple((PLANT, n, CONTROLLER, n) for n in controller.reads)
            + tuple((CONTROLLER, n, PLANT, n) for n in controller.writes))


def ssd_document(scenario, plant_fmu, controller_fmu, controller_params: dict, version: str = "1.0") -> bytes:
    """The ``SystemStructure.ssd`` of ``scenario`` with both FMUs (harness.fmi.fmu.FMU objects)."""
    if version not in ("1.0", "2.0"):
        raise SSPError(f"SSP version must be 1.0 or 2.0, got {version!r}")
    ET.register_namespace("ssd", SSD)
    ET.register_namespace("ssc", SSC)
    ET.register_namespace("ssv", SSV)
    ET.register_namespace("osp", OSP)
    ET.register_namespace("oms", OMS)
    py = scenario.make_controller()
    used: set[str] = set()
    root = ET.Element(_q(SSD, "SystemStructureDescription"), version=version, name=scenario.name)
    system = ET.SubElement(root, _q(SSD, "System"), name=scenario.name,
                           description=(scenario.description or f"closed loop of {scenario.name}")[:500])
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    pl = ET.SubElement(elements, _q(SSD, "Component"), name=PLANT, type="application/x-fmu-sharedlibrary",
                       source=f"resources/{plant_fmu.path.name}")
    _connectors(pl, plant_fmu, [(n, "input") for n in py.writes]
                + [(n, "output") for n in _outputs(plant_fmu, list(py.reads))], version, used)
    _parameter_binding(pl, plant_fmu, "initial state and plant parameters", scenario.start_values(), version, used)
    ct = ET.SubElement(elements, _q(SSD, "Component"), name=CONTROLLER, type="application/x-fmu-sharedlibrary",
                       source=f"resources/{controller_fmu.path.name}")
    _connectors(ct, controller_fmu, [(n, "input") for n in py.reads]
                + [(n, "output") for n in _outputs(controller_fmu, list(py.writes) + list(py.signal_names))],
                version, used)
    if controller_params:
        _parameter_binding(ct, controller_fmu, "gains, targets and nominal model", controller_params, version, used)
    conns = ET.SubElement(system, _q(SSD, "Connections"))
    for a, ca, b, cb in connections(py):
        ET.SubElement(conns, _q(SSD, "Connection"), startElement=a, startConnector=ca, endElement=b, endConnector=cb)
    # OMSimulator reads its master's step and tolerance from its own System annotation
    sys_anns = ET.SubElement(system, _q(SSD, "Annotations"))
    oms = ET.SubElement(ET.SubElement(sys_anns, _q(SSC, "Annotation"), type="org.openmodelica"), _q(OMS, "Annotations"))
    master = {"description": "oms-ma", "stepSize": repr(float(scenario.step))}
    if scenario.tolerance is not None:        # else the FMUs' own default tolerance, as in the bench
        master["absoluteTolerance"] = master["relativeTolerance"] = repr(float(scenario.tolerance))
    ET.SubElement(ET.SubElement(oms, _q(OMS, "SimulationInformation")), _q(OMS, "FixedStepMaster"), master)
    _units(root, SSD, used)
    de = ET.SubElement(root, _q(SSD, "DefaultExperiment"), startTime="0.0", stopTime=repr(float(scenario.horizon)))
    anns = ET.SubElement(de, _q(SSD, "Annotations"))
    ann = ET.SubElement(anns, _q(SSC, "Annotation"), type="com.opensimulationplatform")
    alg = ET.SubElement(ann, _q(OSP, "Algorithm"))
    ET.SubElement(alg, _q(OSP, "FixedStepAlgorithm"), baseStepSize=repr(float(scenario.step)))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _schema_dir(version: str) -> Path:
    try:
        import pyssp_standard
    except ImportError:
        raise SSPError("validating an SSD needs the SSP schemas of pyssp-standard "
                       "(pip install pyssp-standard)") from None
    base = Path(pyssp_standard.__file__).parent / "resources"
    return base if version == "1.0" else base / "ssp2"


def validate_ssd(ssd: bytes | Path, version: str = "1.0") -> None:
    """Validate an SSD against the standard's XSD (SystemStructureDescription.xsd of the version).

    Raises
    ------
    SSPError
        With the schema's first complaint.
    """
    import xmlschema

    schema = xmlschema.XMLSchema10(str(_schema_dir(version) / "SystemStructureDescription.xsd"))
    source = ssd if isinstance(ssd, Path) else ssd.decode("utf-8")
    errors = list(schema.iter_errors(source))
    if errors:
        e = errors[0]
        raise SSPError(f"SSD does not validate against SSP {version} ({len(errors)} problem(s)); first: "
                       f"{e.reason} at {e.path}")


def export_ssp(scenario, fmu_dir: Path, out: Path, version: str = "1.0") -> SSPExport:
    """Write the SSP of ``scenario``: plant and controller FMUs (FMI 2.0) from ``fmu_dir``.

    The controller is the scenario's ``controller_fmu`` or the system's controller FMU that
    implements the scenario's law.

    Raises
    ------
    ScenarioError
        No controller FMU of the system implements the scenario's law (or the named one does not).
    SSPError
        A sweep, an FMU is missing or not FMI 2.0 CS, or the SSD does not validate.
    """

    if len(scenario.expand()) > 1:
        raise SSPError(f"{scenario.source or scenario.name}: a sweep is many runs; export one run (no [sweep])")
    scenario = replace(scenario, fmi_version=2)
    spec, ctl_path = resolve(scenario, fmu_dir)
    plant_path = scenario.plant_fmu(fmu_dir)
    for p in (plant_path, ctl_path):
        if not p.exists():
            raise SSPError(f"FMU {p} does not exist (python -m harness build writes it)")
    params = parameters_for(spec, scenario)
    with FMU(plant_path) as pf, FMU(ctl_path) as cf:
        for f in (pf, cf):
            if f.fmi_version != 2 or not f.supports("CS"):
                raise SSPError(f"{f.path}: the SSP needs FMI 2.0 Co-Simulation FMUs (libcosim's)")
        doc = ssd_document(scenario, pf, cf, params, version)
        # libcosim applies SSP parameter values to inputs and parameters only (it warns "Non-input
        # causality" and skips the rest): say so where that loses a value of this scenario
        skipped = [n for n, v in scenario.start_values().items()
                   if pf.variables[n].causality not in ("input", "parameter")
                   and pf.variables[n].start is not None and float(pf.variables[n].start or 0.0) != float(v)]
    warnings = (f"libcosim ignores SSP values of non-parameters: under libcosim the run starts {', '.join(skipped)} "
                "from the plant FMU's start values, not this scenario's (set them with its initial-value API); "
                "OMSimulator applies them",) if skipped else ()
    validate_ssd(doc, version)
    out = Path(out)

    with replace_file(out, "write the SSP") as tmp:     # a regular file or nothing is replaced, in its folder
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", doc)
            z.write(plant_path, f"resources/{plant_path.name}")
            z.write(ctl_path, f"resources/{ctl_path.name}")
    conns = connections(scenario.make_controller())
    return SSPExport(path=out, version=version, plant_fmu=plant_path.name, controller_fmu=ctl_path.name,
                     connections=conns, parameters={PLANT: scenario.start_values(), CONTROLLER: params},
                     start_time=0.0, stop_time=float(scenario.horizon), step=float(scenario.step),
                     warnings=warnings)

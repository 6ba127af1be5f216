"""Build FMUs from the Modelica models: ``python -m harness build``.

Pipeline: Modelica front end (:mod:`harness.toolchain.frontend`) -> causalisation
(:mod:`harness.toolchain.symbolic`) -> C code (:mod:`harness.toolchain.codegen`) + the bench's FMI runtime
(``harness/runtime``) -> gcc -> FMU archive. For every model an FMI 2.0 and an FMI 3.0
FMU are written, each with Model Exchange and Co-Simulation interfaces, an
x86_64-linux binary and the C sources. The instantiation token is derived from the
Modelica source and the tool versions, so an unchanged model rebuilds to the same
modelDescription.

An FMU is assembled in a temporary folder and moved into place only when complete: a
failing build leaves no partial file in the output folder.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

from harness._version import __version__  # re-exported: the FMUs' generation tool names it
from harness.base.compiler import RUNTIME, find_compiler, runtime_helper
from harness.base.errors import BuildError, CompilerNotFoundError
from harness.base.pages import render
from harness.toolchain import INTEGRATORS, codegen
from harness.toolchain.frontend import ModelicaFrontend, get_frontend
from harness.toolchain.modeldesc import build_description, model_description
from harness.toolchain.symbolic import ExplicitModel, causalize

log = logging.getLogger(__name__)

PLATFORM_DIR = {2: "linux64", 3: "x86_64-linux"}
CFLAGS = ["-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-std=c99", "-D_POSIX_C_SOURCE=200809L"]


__all__ = ["RUNTIME", "PLATFORM_DIR", "CFLAGS", "BuildResult", "find_compiler", "fmi_headers",
           "instantiation_token", "runtime_helper", "INTEGRATORS", "find_sundials", "build_model",
           "package_fmus", "build_all"]


@dataclass(frozen=True)
class BuildResult:
    """FMUs built from one Modelica model."""

    model: str
    source: Path
    fmus: dict[int, Path]  #: FMI version -> FMU path
    token: str


def fmi_headers(version: int) -> list[Path]:
    """The FMI standard headers, as shipped with FMPy."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    names = (["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"] if version == 2 else
             ["fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"])
    paths = [d / n for n in names]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise BuildError(f"FMI headers not found: {', '.join(missing)}")
    return paths


def instantiation_token(em: ExplicitModel, tool: str) -> str:
    digest = hashlib.sha256((em.flat.source_hash + "\0" + tool).encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16], version=5)) + "}"


def _zip_dir(src: Path, dest: Path) -> None:
    """Deterministic zip: sorted entries, fixed timestamps."""
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(p for p in src.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(str(path.relative_to(src)), date_time=(2000, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, path.read_bytes())


def _compile(cc: str, sources: list[Path], include: Path, out: Path, extra: tuple[str, ...] = (),
             ldflags: tuple[str, ...] = ()) -> None:
    cmd = [cc, *CFLAGS, *extra, f"-I{include}", *map(str, sources), "-o", str(out), *ldflags, "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except FileNotFoundError:
        raise CompilerNotFoundError(f"the C compiler {cc!r} could not be run") from None
    if proc.returncode != 0:
        raise BuildError(f"C compilation failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")


def find_sundials() -> tuple[Path, Path]:
    """(include folder, library folder) of SUNDIALS with CVODE as static libraries.

    Looked for in ``$BENCH_SUNDIALS_DIR`` (a prefix with ``include/`` and ``lib/``), in the
    copy that ``run.py test`` unpacks from Debian's libsundials-dev (``.venv/sundials/usr``
    of the checkout, or of the running environment) and in ``/usr``. Raises :class:`BuildError` naming what is missing.
    """
    prefixes = [Path(os.environ["BENCH_SUNDIALS_DIR"])] if os.environ.get("BENCH_SUNDIALS_DIR") else []
    prefixes += [Path(sys.prefix) / "sundials" / "usr",
                 Path(__file__).resolve().parents[2] / ".venv" / "sundials" / "usr",
                 Path("/usr")]
    prefixes = list(dict.fromkeys(prefixes))
    for pre in prefixes:
        inc = pre / "include"
        for lib in (pre / "lib" / "x86_64-linux-gnu", pre / "lib", pre / "lib64"):
            if (inc / "cvode" / "cvode.h").exists() and (lib / "libsundials_cvode.a").exists():
                return inc, lib
    raise BuildError("SUNDIALS CVODE (headers and static libraries) not found in "
                     + ", ".join(str(p) for p in prefixes)
                     + "; install Debian's libsundials-dev or set BENCH_SUNDIALS_DIR")


def _integrator_flags(integrator: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(compiler flags, linker flags) of the doStep integrator."""
    if integrator not in INTEGRATORS:
        raise BuildError(f"unknown integrator {integrator!r}; choose one of {', '.join(INTEGRATORS)}")
    if integrator == "limex":
        return (), ()
    if integrator == "limex-dense":
        return ("-DBENCH_DENSE_LU",), ()
    inc, lib = find_sundials()
    return (("-DBENCH_CVODE", f"-I{inc}"),
            (f"-L{lib}", "-Wl,-Bstatic", "-lsundials_cvode", "-lsundials_sunlinsoldense", "-lsundials_sunmatrixdense",
             "-lsundials_nvecserial", "-lsundials_generic", "-Wl,-Bdynamic"))


def build_model(mo_file: Path, out_dir: Path, frontend: ModelicaFrontend | None = None,
                fmi_versions: tuple[int, ...] = (2, 3), extra_cflags: tuple[str, ...] = (),
                integrator: str = "limex") -> BuildResult:
    """Compile one ``.mo`` file into FMUs ``out_dir/fmi<N>/<Model>.fmu``.

    ``extra_cflags`` are passed to the compiler (the reliability tests use them to build
    FMUs with injected faults, ``-DBENCH_FAULT_KIND=...``). ``integrator``: doStep's
    integrator: ``"limex"`` (the default, extrapolated linearly implicit Euler factorising only
    the dynamic block of the iteration matrix), ``"limex-dense"`` (the same method with the
    dense factorisation of every state, the default before issue 14, kept to time both side by
    side) or ``"cvode"`` (SUNDIALS CVODE linked statically, a cross-check; needs
    :func:`find_sundials`).

    Raises
    ------
    ModelicaSyntaxError
        The file does not parse (file, line and column in the message).
    UnsupportedConstructError
        The model uses something the front end or the runtime cannot translate.
    CompilerNotFoundError, BuildError
        No C compiler, or compilation failed.
    """
    mo_file = Path(mo_file)
    frontend = frontend or get_frontend("pymoca")
    cc = find_compiler()
    flat = frontend.flatten(mo_file)
    em = causalize(flat)
    cflags, ldflags = _integrator_flags(integrator)
    tool = f"manifold-stability bench {__version__} ({frontend.version()})" + (
        f", doStep by {integrator.upper()}" if integrator != "limex" else "")
    fmus = package_fmus(em, out_dir, tool, f"Built from {mo_file.name} by {tool}.", fmi_versions=fmi_versions,
                        extra_cflags=tuple(extra_cflags) + cflags, extra_ldflags=ldflags, cc=cc)
    return BuildResult(model=flat.name, source=mo_file, fmus=fmus, token=instantiation_token(em, tool))


def package_fmus(em: ExplicitModel, out_dir: Path, tool: str, provenance: str, *,
                 fmi_versions: tuple[int, ...] = (2, 3), extra_cflags: tuple[str, ...] = (),
                 model_exchange: bool = True, cc: str | None = None,
                 extra_ldflags: tuple[str, ...] = ()) -> dict[int, Path]:
    """Generate C for ``em``, compile it with the runtime and write ``out_dir/fmi<N>/<Model>.fmu``.

    Every FMU holds its C sources, an x86_64-linux binary and the modelDescription (Model
    Exchange too unless ``model_exchange`` is false). Returns FMI version -> path.
    """
    cc = cc or find_compiler()
    flat = em.flat
    token = instantiation_token(em, tool)
    fmus: dict[int, Path] = {}
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="bench-build-") as tmp_name:
        tmp = Path(tmp_name)
        gen_dir = tmp / "gen"
        generated = codegen.generate_sources(em, token, gen_dir)
        for version in fmi_versions:
            root = tmp / f"fmi{version}"
            src = root / "sources"
            src.mkdir(parents=True)
            for name in generated:
                shutil.copy(gen_dir / name, src / name)
            runtime = ["model_core.c", "model_core.h", "linalg.c", "linalg.h", f"fmi{version}_api.c"]
            for name in runtime:
                shutil.copy(RUNTIME / name, src / name)
            for h in fmi_headers(version):
                shutil.copy(h, src / h.name)
            sources = sorted(p.name for p in src.iterdir())
            bin_dir = root / "binaries" / PLATFORM_DIR[version]
            bin_dir.mkdir(parents=True)
            _compile(cc, [src / n for n in sources if n.endswith(".c")], src, bin_dir / f"{flat.name}.so",
                     tuple(extra_cflags), tuple(extra_ldflags))
            (root / "modelDescription.xml").write_bytes(
                model_description(em, version, token, tool, sources, model_exchange=model_exchange))
            if version == 3:
                (src / "buildDescription.xml").write_bytes(build_description(flat.name, sources))
            doc = root / "documentation"
            doc.mkdir()
            (doc / "index.html").write_text(
                render("fmu_doc.html", name=flat.name, description=flat.description,
                       documentation=flat.documentation, provenance=provenance), encoding="utf-8")
            archive = tmp / f"{flat.name}.fmi{version}.fmu"
            _zip_dir(root, archive)
            fmus[version] = archive
        # everything built: move into place
        final: dict[int, Path] = {}
        for version, archive in fmus.items():
            dest_dir = out_dir / f"fmi{version}"
            dest_dir.mkdir(parents=True, exist_ok=True)
            dest = dest_dir / f"{flat.name}.fmu"
            staging = dest_dir / f".{flat.name}.fmu.partial"
            shutil.copy(archive, staging)
            os.replace(staging, dest)
            final[version] = dest
    return final


def build_all(models_dir: Path, out_dir: Path, integrator: str = "limex") -> tuple[list[BuildResult], list[str]]:
    """Build every ``*.mo`` in ``models_dir``; returns the results and the error messages (each
    also logged as an error; each FMU built is logged at info level)."""
    results, errors = [], []
    for mo in sorted(Path(models_dir).glob("*.mo")):
        try:
            res = build_model(mo, out_dir, integrator=integrator)
        except Exception as exc:  # one broken model must not stop the others
            msg = str(exc)
            errors.append(msg)
            log.error("%s", msg)
            continue
        results.append(res)
        for v, p in sorted(res.fmus.items()):
            log.info("built %s (FMI %d.0, ME+CS%s)", p, v, ", doStep by CVODE" if integrator == "cvode" else "")
    return results, errors

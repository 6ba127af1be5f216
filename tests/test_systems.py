"""The system registry: entry points (the bench's own and a user's package) and paths."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import replace
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from harness.base.errors import ScenarioError
from harness.spec import registry as systems
from harness.spec.registry import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "planar_reach"


def test_the_bench_registers_its_systems_as_entry_points():
    eps = {ep.name: ep.value for ep in entry_points(group=systems.ENTRY_POINT_GROUP)}
    assert eps == {"handwriting": "harness.systems.handwriting:SYSTEM", "finger": "harness.systems.finger:SYSTEM"}
    assert systems.by_model("HandwritingRobot").name == "handwriting"
    assert systems.by_model("FingerObject").name == "finger"


def test_a_user_package_registers_a_system_by_entry_point(tmp_path):
    """An installed distribution (a dist-info on sys.path) that declares the group: its system
    is found by model name, with no path in the scenario."""
    dist = tmp_path / "user_reach-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: user-reach\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{systems.ENTRY_POINT_GROUP}]\nreach = user_reach:SYSTEM\n")
    (tmp_path / "user_reach.py").write_text(textwrap.dedent(f"""
        from harness.spec.registry import load_path
        SYSTEM = load_path({str(EXAMPLE)!r})
        """))
    code = ("from harness.spec import registry as S; from harness.spec.registry import parse_scenario; "
            "s = parse_scenario({'name': 'x', 'model': 'PlanarReach'}, 'x.toml'); "
            "print(sorted(S.registry()), type(s).__name__, S.of(s).source.startswith('entry point'))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**__import__("os").environ, "PYTHONPATH": str(tmp_path)})
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["['finger',", "'handwriting',", "'planar_reach']", "ReachScenario", "True"]


def test_system_paths_and_their_errors(tmp_path):
    s = parse_scenario({"name": "x", "system": str(EXAMPLE)}, str(tmp_path / "s.toml"))
    assert type(s).__name__ == "ReachScenario" and s.model == "PlanarReach"
    with pytest.raises(ScenarioError, match="no such system folder or .py file"):
        parse_scenario({"name": "x", "system": "nowhere"}, str(tmp_path / "s.toml"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ScenarioError, match="neither system.py nor __init__.py"):
        parse_scenario({"name": "x", "system": "empty"}, str(tmp_path / "s.toml"))
    (tmp_path / "nosys.py").write_text("X = 1\n")
    with pytest.raises(ScenarioError, match="defines no SYSTEM"):
        parse_scenario({"name": "x", "system": "nosys.py"}, str(tmp_path / "s.toml"))
    (tmp_path / "broken.py").write_text("import not_a_module_anywhere\n")
    with pytest.raises(ScenarioError, match="cannot import the system: ModuleNotFoundError"):
        parse_scenario({"name": "x", "system": "broken.py"}, str(tmp_path / "s.toml"))
    with pytest.raises(ScenarioError, match="'HandwritingRobot' is not the model of system 'planar_reach'"):
        parse_scenario({"name": "x", "system": str(EXAMPLE), "model": "HandwritingRobot"}, str(tmp_path / "s.toml"))


def test_a_system_record_and_its_scenario_schema_are_checked_on_load(tmp_path):
    """The System record is validated (a threshold that is not a number, named by its key) and the
    scenario class's schema is built when the system loads (an annotation that names nothing)."""
    head = textwrap.dedent("""
        from __future__ import annotations
        from dataclasses import dataclass
        from typing import ClassVar
        from harness.spec.scenario import ScenarioBase
        from harness.spec.system import System

        @dataclass(frozen=True)
        class S(ScenarioBase):
            system: ClassVar[str] = "tiny"
            model: str = "Tiny"
        """)
    (tmp_path / "bad_threshold.py").write_text(head + textwrap.dedent("""
        SYSTEM = System(name="tiny", model="Tiny", scenario=S, checks=lambda *a: [], check_names=lambda s: (),
                        thresholds={"m1.x_err": "tiny"})
        """))
    with pytest.raises(ScenarioError, match=r"bad_threshold.py: thresholds.m1.x_err: must be a valid number, "
                                            r"got 'tiny'$"):
        systems.load_path(tmp_path / "bad_threshold.py")
    (tmp_path / "bad_schema.py").write_text(
        head.replace('"tiny"', '"tiny2"')
        .replace('model: str = "Tiny"', 'model: str = "Tiny"\n    gain: NoSuchType = 1.0')
        + 'SYSTEM = System(name="tiny2", model="Tiny2", scenario=S, checks=lambda *a: [], check_names=lambda s: ())\n')
    with pytest.raises(ScenarioError, match=r"bad_schema.py: the scenario class S: the schema S cannot be built: "
                                            r"NameError: name 'NoSuchType' is not defined$"):
        systems.load_path(tmp_path / "bad_schema.py")


def test_unknown_model_names_the_known_ones():
    with pytest.raises(ScenarioError, match="unknown model 'FingerObjekt'.*closest: FingerObject"):
        parse_scenario({"name": "x", "model": "FingerObjekt"}, "s.toml")
    with pytest.raises(ScenarioError, match="missing key 'model'"):
        parse_scenario({"name": "x"}, "s.toml")


def test_thresholds_of_a_study_of_several_systems():
    """A system's own threshold overrides its runs only; an unknown name is an error anywhere."""
    from harness.base.errors import ThresholdError
    from harness.checks import thresholds_for
    from harness.spec.registry import load_scenario

    arm = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    reach = load_scenario(EXAMPLE / "reach.toml")
    assert thresholds_for(reach, {"reach.x_err": 1e-3})["reach.x_err"] == 1e-3
    assert "reach.x_err" not in thresholds_for(arm, {"reach.x_err": 1e-3})
    assert thresholds_for(arm, {"m1.x_err": 1e-5})["m1.x_err"] == 1e-5
    with pytest.raises(ThresholdError, match="unknown threshold.*m1.x_er "):
        thresholds_for(arm, {"m1.x_er": 1.0})
    with pytest.raises(ThresholdError, match="reach.toml.*unknown threshold.*bogus"):
        thresholds_for(replace(reach, thresholds={"bogus": 1.0}))

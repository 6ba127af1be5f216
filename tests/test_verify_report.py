"""Checks and reports: verdicts that a CI job can fail on and a person can read."""
from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import pole_matching, poles_of

from harness.checks import run_checks as handwriting_checks
from harness.checks import thresholds_for
from harness.reference import handwriting as hw
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"


def verify_cli(fmu_dir, reports, *args):
    return subprocess.run([sys.executable, "-m", "harness", "verify", "--no-build", "--out", str(fmu_dir),
                           "--reports", str(reports), *map(str, args)], capture_output=True, text=True,
                          timeout=900, cwd=ROOT)


@pytest.fixture(scope="module")
def default_report(fmu_dir, tmp_path_factory):
    """The fast end-to-end study: the default scenario through the CLI."""
    reports = tmp_path_factory.mktemp("reports")
    proc = verify_cli(fmu_dir, reports, "--study", "e2e", EQ5)
    return proc, reports / "e2e"


def test_default_study_passes_and_writes_every_artefact(default_report):
    proc, out = default_report
    assert proc.returncode == 0, proc.stderr
    assert "e2e: PASS" in proc.stderr
    progress = [ln for ln in proc.stderr.splitlines() if ln.startswith("progress: e2e: ")]
    assert progress and "1/1 runs" in progress[-1] and "elapsed" in progress[-1] and "left" in progress[-1], \
        proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"] and summary["n_runs"] == 1
    checks = {c["name"]: c for c in summary["runs"][0]["checks"]}
    assert set(checks) == {"run", "energy_balance", "lyapunov", "m1", "constraint", "contact", "nullspace", "stability"}
    assert all(c["verdict"] == "pass" for c in checks.values())
    assert checks["contact"]["metric"] > 0.15                     # λ(0+) ≈ 0.20 N (Table 3)
    assert checks["m1"]["details"]["settle_2pct_s"] < 5.0
    assert checks["nullspace"]["metric"] < 0.05
    csv = out / summary["runs"][0]["data"]
    assert csv.exists() and "lambda" in csv.read_text().splitlines()[0]


def test_junit_reads_back_with_one_testcase_per_check(default_report):
    """junitparser (the reader CI plugins build on) reads the file: one suite per run, one case
    per check, the same verdicts and metrics as summary.json."""
    from junitparser import JUnitXml, Properties

    _, out = default_report
    summary = json.loads((out / "summary.json").read_text())
    suites = list(JUnitXml.fromfile(str(out / "junit.xml")))
    assert len(suites) == 1 and suites[0].tests == 8 and suites[0].failures == 0
    cases = {c.name: c for c in suites[0]}
    checks = {c["name"]: c for c in summary["runs"][0]["checks"]}
    assert set(cases) == set(checks)
    for name, c in cases.items():
        assert c.is_passed == (checks[name]["verdict"] == "pass")
        assert c.classname == f"{summary['study']}.handwriting_eq5"
        props = {p.name: p.value for p in c.child(Properties)}
        assert float(props["metric"]) == checks[name]["metric"]
        assert {"metric", "threshold", "where"} <= set(props)


def test_stability_poles_agree_with_the_reference_linearisation(default_report):
    """The FMU-based poles against a central-difference Jacobian of the numpy closed loop, at
    the equilibrium the check reports; the numpy model confirms it is one (f = 0 there) and that
    it lies near the run's final state."""
    _, out = default_report
    summary = json.loads((out / "summary.json").read_text())
    st = next(c for c in summary["runs"][0]["checks"] if c["name"] == "stability")
    poles = poles_of(st["details"])
    import pandas as pd

    df = pd.read_csv(out / summary["runs"][0]["data"])
    x_end = df[[f"q[{i}]" for i in range(1, 5)] + [f"qd[{i}]" for i in range(1, 5)]].iloc[-1].to_numpy()
    x = np.array(st["details"]["equilibrium"])
    f = lambda s: hw.rhs(0.0, s, lambda t, q, qd: hw.eq5_torque(q, qd))
    assert np.linalg.norm(f(x)) < 1e-6 < np.linalg.norm(f(x_end))       # an equilibrium; the final state is not
    assert np.isclose(np.linalg.norm(x - x_end), st["details"]["equilibrium_distance"]) and \
        st["details"]["equilibrium_distance"] < 1e-3
    eps = 1e-7
    A = np.column_stack([(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(8)])
    for a, b in pole_matching(poles, np.linalg.eigvals(A)):
        assert abs(a - b) <= 1e-3 * max(1.0, abs(b)), (a, b)
    assert st["details"]["zero_modes"] == 1
    assert min(p.real for p in poles) < -3000          # the damped distal link near -3900 1/s


def test_report_reads_well_in_a_real_browser(default_report, tmp_path):
    """Headless Chromium renders the page; the screenshot shows the green PASS banner."""
    from PIL import Image

    _, out = default_report
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    assert chromium, "Debian's chromium is needed for this test (run.py installs it)"
    shot = tmp_path / "shot.png"
    proc = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                           "--no-first-run", "--disable-background-networking", "--disable-component-update",
                           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,1600",
                           f"--screenshot={shot}", (out / "index.html").as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert shot.exists(), proc.stderr
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[0] >= 1000 and img.shape[1] >= 1200
    green = (np.abs(img - np.array([0xE3, 0xF6, 0xE3])).sum(axis=2) < 12).sum()
    assert green > 2000                              # the PASS banner and pass cells
    assert img.std() > 20                            # text and plots, not a blank page
    html = (out / "index.html").read_text()
    assert "http://" not in html and "https://" not in html           # self-contained
    figs = re.findall(r'src="data:image/svg\+xml;base64,([^"]+)"', html)
    assert figs and all(b"<svg" in base64.b64decode(f)[:2000] for f in figs)   # vector figures


def _checks(runner, s):
    r = runner.run(s)
    return r, {c.name: c for c in handwriting_checks(r, s, thresholds_for(s), runner.linearize)}


def test_flipped_damping_fails_lyapunov(handwriting_fmus):
    s = load_scenario(EQ5)
    s = replace(s, horizon=0.02, record_every=1, controller=replace(s.controller, fault="flip_damping"))
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        r, c = _checks(runner, s)
    assert not c["lyapunov"].passed
    assert c["lyapunov"].metric > 1.0                # E grows by more than E(0)
    assert c["constraint"].passed or not r.ok


def test_dropped_gravity_compensation_fails_convergence_and_lyapunov(handwriting_fmus):
    s = load_scenario(EQ5)
    s = replace(s, controller=replace(s.controller, fault="drop_gravity"))
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        r, c = _checks(runner, s)
    assert r.ok
    assert not c["m1"].passed and "x_err" in c["m1"].message
    assert not c["lyapunov"].passed
    assert c["constraint"].passed and c["contact"].passed


def test_high_gain_lifts_the_pen_and_the_contact_check_says_so(handwriting_fmus):
    s = load_scenario(EQ5)
    s = replace(s, horizon=0.2, record_every=1, controller=replace(s.controller, k=30.0))
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        r, c = _checks(runner, s)
    con = c["contact"]
    assert not con.passed and con.metric < 0
    assert con.details["time_below_s"] > 0.01 and 0 < con.where < 0.1
    assert "lift off" in con.message


def test_broken_controller_makes_the_cli_fail_with_junit_failures(fmu_dir, tmp_path):
    bad = tmp_path / "broken.toml"
    text = EQ5.read_text().replace('law = "eq5"', 'law = "eq5"\nfault = "flip_damping"')
    bad.write_text(text.replace("horizon = 5.0", "horizon = 0.02").replace("record_every = 10", "record_every = 1"))
    proc = verify_cli(fmu_dir, tmp_path / "reports", "--study", "broken", bad)
    assert proc.returncode == 1 and "broken: FAIL" in proc.stderr
    from junitparser import JUnitXml

    cases = {c.name: c for s in JUnitXml.fromfile(str(tmp_path / "reports" / "broken" / "junit.xml")) for c in s}
    assert cases["lyapunov"].is_failure and "E" in cases["lyapunov"].result[0].message
    html = (tmp_path / "reports" / "broken" / "index.html").read_text()
    assert "FAIL" in html and "Failing runs (1)" in html


def test_thresholds_come_from_config_scenario_and_command_line(fmu_dir, tmp_path):
    th = thresholds_for(None)
    assert th["m1.x_err"] == 1e-4 and th["contact.min_lambda"] == 0.0
    s = replace(load_scenario(EQ5), thresholds={"m1.x_err": 1e-3})
    assert thresholds_for(s)["m1.x_err"] == 1e-3
    assert thresholds_for(s, {"m1.x_err": 2e-3})["m1.x_err"] == 2e-3
    with pytest.raises(KeyError, match="unknown threshold"):
        thresholds_for(None, {"m1.xx": 1.0})
    short = tmp_path / "short.toml"
    short.write_text(EQ5.read_text().replace("horizon = 5.0", "horizon = 0.5\nmax_horizon = 0.5"))
    # 0.5 s, not continued, is too short to settle: m1 cannot decide by default (converging), and
    # passes when the thresholds say so; a threshold that the run violates fails it
    outcome = lambda study: {c["name"]: c["verdict"] for c in json.loads(
        (tmp_path / "r" / study / "summary.json").read_text())["runs"][0]["checks"]}["m1"]
    assert verify_cli(fmu_dir, tmp_path / "r", "--study", "a", short).returncode == 0 and outcome("a") == "inconclusive"
    loose = ["--threshold", "m1.x_err=0.1", "--threshold", "m1.y_err=0.1", "--threshold", "m1.qd_norm=10",
             "--threshold", "m1.lambda_err=1", "--threshold", "m1.phid=1"]
    assert verify_cli(fmu_dir, tmp_path / "r", "--study", "b", short, *loose).returncode == 0 and outcome("b") == "pass"
    assert verify_cli(fmu_dir, tmp_path / "r", "--study", "c", short, "--threshold",
                      "constraint.max_phi=1e-30").returncode == 1


def test_a_report_keeps_its_attachments_when_its_folder_is_replaced(tmp_path):
    """The paper's figures and tables are written into the folder the report then replaces as a
    whole: they are attachments, copied into the new folder (they were lost once)."""
    from harness.base.ownership import write_marker
    from harness.report.verification import StudyReport, write_report

    out = tmp_path / "paper"
    out.mkdir()
    write_marker(out, "verify", "paper")                 # as the main job marks it before writing the figures
    (out / "table.csv").write_text("a,b\n1,2\n")
    (out / "stale.txt").write_text("from the report before")
    write_report(StudyReport(name="paper", attachments=[out / "table.csv"]), out)
    assert (out / "table.csv").read_text() == "a,b\n1,2\n"
    assert (out / "index.html").exists() and not (out / "stale.txt").exists()


def test_report_escapes_what_the_files_say(fmu_dir, tmp_path):
    """Names, descriptions and messages come from users' files: the templates escape them, so a
    scenario cannot inject markup into the page (autoescape), and the JUnit file stays XML."""
    from junitparser import JUnitXml

    from harness.studies.verify import load_all, verify

    p = tmp_path / "evil.toml"
    p.write_text((ROOT / "scenarios" / "handwriting_eq5.toml").read_text()
                 .replace('name = "handwriting_eq5"', 'name = "<script>alert(1)</script>&\\u0001"')
                 .replace("horizon = 5.0", "horizon = 0.01"))
    rep = verify("evil", load_all([p]), fmu_dir, tmp_path / "r", description="<b>bold</b> & more")
    page = (tmp_path / "r" / "evil" / "index.html").read_text()
    assert "<script>alert(1)</script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;&amp;" in page
    assert "<b>bold</b>" not in page and "&lt;b&gt;bold&lt;/b&gt; &amp; more" in page
    (suite,) = JUnitXml.fromfile(str(tmp_path / "r" / "evil" / "junit.xml"))
    assert suite.name == f"evil.{rep.runs[0].scenario.name}".replace("\x01", "\ufffd")   # XML has no U+0001

"""benchmarks/paper.py and the report: a chain smoke run of every study (default), the CLI's errors,
and the real --quick run on the shipped IC3X model (default run: it takes about a minute)."""
import ast
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hsv_rom_sim.plants.chain import SpringMassChain
from hsv_rom_sim.rom.model_file import paper_model_path
from hsv_rom_sim.rom.training import TrainConfig, train

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))   # benchmarks/paper/ (the studies, not in the installed package)

from benchmarks.paper import claims as pc
from benchmarks.paper import cli, render
from benchmarks.paper import run as pr
from benchmarks.paper.compression import CompressionConfig
from benchmarks.paper.maneuver import ManeuverConfig
from benchmarks.paper.stability import StabilityConfig
from benchmarks.paper.truncation import TruncationConfig

HEADLINE = ("maneuver_mean_norm_error", "maneuver_max_norm_error", "maneuver_speedup",
            "maneuver_speedup_compressed")


@pytest.fixture(scope="module")
def chain_model():
    plant = SpringMassChain(n_masses=3, order=3)
    cfg = TrainConfig(plant="chain", plant_args=plant.config(), forms=("1step",), orders=(3,),
                      n_train=400, n_test=50, sample_budget=400, seed=2)
    return train(cfg, plant=plant).model


def test_smoke_report_every_study_on_the_chain(chain_model, tmp_path):
    cfg = pr.ReportConfig(
        name="smoke",
        stability=StabilityConfig(spring_orders=(2,), m_values=(8, 16, 32), t_final_s=2.0, dt_s=0.02),
        maneuver=ManeuverConfig(amplitude_si=0.5, repeats=1, rk45_repeats=1, rate_calls=50),
        truncation=TruncationConfig(method="projection", n_train=400, rk45=False),
        compression=CompressionConfig(tolerances=(1e-10, 1e-6, 1e-3), repeats=1, n_test=200,
                                      select_nrmse=1e-6))
    res = pr.run_report(cfg, model=chain_model)
    for k in HEADLINE:
        assert res[k] is not None and res[k] >= 0
    assert res["maneuver_max_norm_error"] < 1e-8           # the cubic chain ROM is exact
    assert res["maneuver_compression_tol"] == 1e-3          # the sweep's largest exact tolerance
    assert set(res["timings_s"]) >= {"stability", "maneuver", "truncation", "compression"}
    claims = {c["claim"] for c in res["claims"]}
    assert any("mean normalized error" in c for c in claims)
    assert any("truncation" in c for c in claims)
    json.dumps(res, allow_nan=False)                        # strict JSON
    figs = render.write_plots(res, tmp_path)
    assert set(figs) == set(render.FIGURES)
    for p in figs.values():
        assert Path(p).stat().st_size > 5000
    doc = tmp_path / "docs" / "report.md"
    render.write_markdown(res, doc, figs, "python benchmarks/paper.py --smoke")
    text = doc.read_text()
    assert "## Paper vs ours" in text and "Stable** means" in text
    for name in render.FIGURES.values():
        assert f"(../{name})" in text                       # links relative to the document
    # the report can be rebuilt from the JSON alone
    js = tmp_path / "run.json"
    js.write_text(json.dumps(res, allow_nan=False))
    again = tmp_path / "again"
    assert cli.main(["--out", str(again), "--from-json", str(js), "--doc", str(again / "r.md")]) == 0
    assert (again / "r.md").read_text().count("| ") > 50
    assert len(list(again.glob("fig*.png"))) == len(render.FIGURES)


def test_cli_reports_a_missing_model(tmp_path, capsys):
    rc = cli.main(["--quick", "--out", str(tmp_path), "--model", str(tmp_path / "none.npz"),
                  "--studies", "maneuver", "--quiet"])
    assert rc == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_rejects_unknown_study(tmp_path):
    with pytest.raises(SystemExit):
        cli.main(["--quick", "--out", str(tmp_path), "--studies", "maneuver,bogus"])


def test_presets():
    q, f = pr.preset("quick"), pr.preset("full")
    assert max(f.stability.m_values) == 2 ** 14 and min(f.stability.m_values) == 2
    assert f.stability.spring_orders == (2, 4, 6) and len(f.stability.forms) == 2
    assert max(q.stability.m_values) < max(f.stability.m_values)
    assert f.maneuver.dt_s == q.maneuver.dt_s == 1e-3
    with pytest.raises(ValueError, match="preset"):
        pr.preset("medium")


def test_the_studies_are_outside_the_installed_package():
    """benchmarks/paper/ is found only from the repository root: setup.py's find_packages() does
    not descend into benchmarks/ (no __init__.py), and no module of hsv_rom_sim imports it."""
    pkg = ROOT / "hsv_rom_sim"
    assert not (pkg / "analysis" / "studies").exists()
    assert (ROOT / "benchmarks" / "paper" / "__init__.py").exists()
    assert not (ROOT / "benchmarks" / "__init__.py").exists()
    for f in pkg.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            assert not [n for n in names if n.split(".")[0] == "benchmarks"], f"{f} imports {names}"


def test_python_m_benchmarks_paper_is_the_same_command():
    p = subprocess.run([sys.executable, "-m", "benchmarks.paper", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "--from-json" in p.stdout


@pytest.mark.slow     # a long study (110-145 s on a 2-core host): make test-all; the smoke report covers the machinery
@pytest.mark.skipif(not paper_model_path().exists(), reason="the shipped IC3X model is not built")
def test_quick_run_of_benchmarks_paper(tmp_path):
    t = time.perf_counter()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "paper.py"), "--quick", "--quiet",
                        "--out", str(tmp_path), "--json", str(tmp_path / "q.json")],
                       capture_output=True, text=True, env=env, timeout=300)
    wall = time.perf_counter() - t
    assert p.returncode == 0, p.stderr[-2000:]
    assert wall < 180, f"--quick took {wall:.0f} s"
    res = json.loads((tmp_path / "q.json").read_text())
    assert res["maneuver_mean_norm_error"] <= pc.TARGETS["mean_norm_error"]
    assert res["maneuver_max_norm_error"] <= pc.TARGETS["max_norm_error"]
    assert res["maneuver_speedup"] > 1 and res["maneuver_speedup_compressed"] > 1
    assert (tmp_path / "paper-reproduction.md").exists()
    assert len(list(tmp_path.glob("fig*.png"))) == len(render.FIGURES)

"""Table II verdicts never mislead: an unsettled run fails settling, a check that does not apply
to its scenario is n/a (neither pass nor FAIL), wherever the verdict is shown."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.csv
import pytest

from cosim.metrics import CHECKS, NOT_SETTLED, table_ii_checks, table_ii_limits, verdict
from fmu.parameters import PAPER

ROOT = Path(__file__).resolve().parents[2]
LIMITS = table_ii_limits(PAPER.Go, PAPER.Io, PAPER.Rc)


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})


def metrics(peak: float, final: float, settling: float) -> dict[str, float]:
    return {"peak_gap_dev_m": peak, "peak_u_coil_V": 30.0, "settling_time_s": settling,
            "steady_state_error_m": final, "rms_gap_dev_m": 1e-3, "rms_accel_m_s2": 0.1}


def test_a_run_still_outside_the_band_at_its_stop_time_fails_settling():
    # 1 s of the track: 5.3 mm of 5.7 mm left, "settling" 1.0 s is only where it stopped
    checks = table_ii_checks(metrics(5.7e-3, 5.3e-3, 1.0), LIMITS, "track")
    assert checks["settling_time_s"]["pass"] is False
    assert checks["settling_time_s"]["note"] == NOT_SETTLED
    settled = table_ii_checks(metrics(5.7e-3, 1e-6, 2.1), LIMITS, "track")
    assert settled["settling_time_s"]["pass"] is True and "note" not in settled[
        "settling_time_s"]


@pytest.mark.parametrize("scenario", ["random", "none"])
def test_settling_and_steady_state_do_not_apply_where_the_disturbance_never_ends(scenario):
    # `none`: a zero peak has a zero band, and 1.7e-18 m would FAIL it
    checks = table_ii_checks(metrics(1.7e-18, 1.7e-18, 0.0), LIMITS, scenario)
    assert [verdict(checks[k]) for k in CHECKS] == ["pass", "pass", "n/a", "n/a"]
    assert scenario in checks["steady_state_error_m"]["note"]


def test_cli_prints_not_settled_and_fails_settling(fmus, tmp_path):
    p = cli("run", "--plant", str(fmus.fmi2), "--stop", "1", "--no-plot", "--out", "r",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "not settled in 1.000 s" in p.stdout and "settling 1.000 s" not in p.stdout
    assert "settling_time_s FAIL (not settled by the stop time)" in p.stdout
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["table_ii"]["settling_time_s"]["pass"] is False
    assert summary["table_ii"]["settling_time_s"]["note"] == NOT_SETTLED


def test_cli_none_scenario_is_n_a_not_fail(fmus, tmp_path):
    p = cli("run", "--plant", str(fmus.fmi2), "--scenario", "none", "--stop", "0.2",
            "--no-plot", "--out", "r", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "FAIL" not in p.stdout
    assert "steady_state_error_m n/a" in p.stdout and "settling_time_s n/a" in p.stdout
    table = json.loads((tmp_path / "r" / "summary.json").read_text())["table_ii"]
    assert table["steady_state_error_m"]["pass"] is None
    assert table["peak_gap_dev_m"]["pass"] is True


def test_cli_random_run_prints_its_rms_metrics_and_no_settling(fmus, tmp_path):
    p = cli("run", "--plant", str(fmus.fmi2), "--scenario", "random", "--stop", "0.2",
            "--no-plot", "--out", "r", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    first = p.stdout.splitlines()[0]
    assert "RMS gap deviation" in first and "RMS acceleration" in first
    assert "settling" not in first and "steady-state" not in first
    assert "settling_time_s n/a" in p.stdout and "FAIL" not in p.stdout


def test_sweep_table_leaves_n_a_checks_empty(tmp_path):
    (tmp_path / "sweep.toml").write_text(
        '[run]\nstop_s = 0.2\n[factors]\n"scenario.name" = ["track", "random"]\n')
    p = cli("sweep", "sweep.toml", "--out", "out", "--workers", "1", "--no-plot",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rows = {r["scenario.name"]: r for r in pyarrow.csv.read_csv(
        tmp_path / "out" / "sweep.csv").to_pylist()}
    assert rows["random"]["pass.settling_time_s"] is None
    assert rows["random"]["pass.steady_state_error_m"] is None
    assert rows["random"]["table_ii_pass"] is True  # the peaks, all that applies, pass
    # 0.2 s of the track: not settled, and so no Table II pass
    assert rows["track"]["pass.settling_time_s"] is False
    assert rows["track"]["table_ii_pass"] is False


def test_sweep_figures_leave_out_the_runs_a_metric_does_not_apply_to(tmp_path, monkeypatch):
    import matplotlib
    import pyarrow as pa

    from cosim.sweep import figures

    matplotlib.use("Agg")
    table = pa.table({"case": [0, 1, 2], "scenario.name": ["track", "random", "random"],
                      "status": ["completed"] * 3, "settling_time_s": [2.0, 0.2, 0.2],
                      "pass.settling_time_s": [True, None, None]})
    drawn = []
    monkeypatch.setattr(figures, "save", lambda fig, path: drawn.append(fig) or path)
    figures.metric_figures(table, ["scenario.name"], tmp_path, metrics=("settling_time_s",))
    (points,) = drawn[0].axes[0].get_lines()
    assert list(points.get_ydata()) == [2.0]  # the track run alone
    drawn.clear()
    figures.metric_figures(table.slice(1), ["scenario.name"], tmp_path,
                           metrics=("settling_time_s",))
    assert drawn == []  # random runs only: no settling figure at all

"""What `regress` shows: a line per case as it finishes, one mark for "no worst time" in both
modes, and the report's plots with units on their axes."""

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import matplotlib.figure
import pytest

from cosim.regress.compare import SignalCheck
from cosim.regress.report import rows, write_markdown
from cosim.regress.runner import check_case, select_cases

CASE = "plant-steps-cs-fmi2"  # a 0.4 s run of the project's plant: G is its gap, in m
WORKTREE = Path(__file__).resolve().parents[3]


def _check(mode: str, *signals: SignalCheck):
    return SimpleNamespace(case=SimpleNamespace(title="c"), problems=[], notes=[],
                           comparison=SimpleNamespace(mode=mode, grid_problem="",
                                                      signals=list(signals)))


def test_no_worst_time_is_the_same_mark_in_strict_and_loose_mode():
    exact = SignalCheck("x", True, worst_error=0.0, tolerance=1e-6, worst_time_s=0.0)
    band = SignalCheck("x", True, worst_error=0.0, tolerance=0.1, worst_time_s=math.nan,
                       band_test=True)
    (strict_row,) = rows([_check("strict", exact)])
    (loose_row,) = rows([_check("loose", band)])
    assert strict_row[4] == loose_row[4] == "—"
    near = SignalCheck("x", True, worst_error=5e-7, tolerance=1e-6, worst_time_s=1.25)
    assert rows([_check("strict", near)])[0][4] == "1.25"  # a worst sample has its time


@pytest.fixture
def refs(tmp_path, reference_dir):
    shutil.copytree(reference_dir / CASE, tmp_path / "refs" / CASE)
    return tmp_path / "refs"


def _spoil(refs: Path) -> None:
    """G of the reference off by 100 tolerances at t = 0.2 s: the case fails on G only."""
    csv = refs / CASE / f"{CASE}_ref.csv"
    lines = csv.read_text().splitlines()
    cells = lines[201].split(",")
    cells[1] = repr(float(cells[1]) + 1e-5)
    lines[201] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")


def _regress(*argv):
    return subprocess.run([sys.executable, "-m", "cosim", "regress", *argv], capture_output=True,
                          text=True, cwd=WORKTREE, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(WORKTREE)})


def test_each_case_is_reported_as_it_finishes(fmus, refs):
    p = _regress("--reference", str(refs), "--case", CASE)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[0] == f"[1/1] {CASE}: pass"
    _spoil(refs)
    p = _regress("--reference", str(refs), "--case", CASE)
    assert p.returncode == 1, p.stderr
    assert p.stdout.splitlines()[0] == f"[1/1] {CASE}: FAIL (G)"
    assert p.stdout.splitlines()[1].startswith("case ")  # then the table


def test_the_report_plot_labels_its_axes_with_units(fmus, refs, tmp_path, monkeypatch):
    _spoil(refs)
    (case,) = select_cases(CASE)
    check = check_case(case, refs)
    labels = []
    savefig = matplotlib.figure.Figure.savefig

    def recording(fig, *args, **kwargs):
        labels.append([(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes])
        return savefig(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", recording)
    write_markdown([check], tmp_path / "r.md")
    assert labels == [[("", "G [m]"), ("time [s]", "|result − reference| [m]")]]

"""`maglev-cosim reproduce` regenerates exactly what is committed in results/ and the README,
and says what it wrote as it goes."""

import os
import subprocess
import sys
from pathlib import Path

from cosim.reproduce import RUNS

ROOT = Path(__file__).resolve().parents[2]
FIGURES = ("fig2_track_input.png", "fig3_gap_voltage.png", "fig4_current_velocity.png",
           "fig5_load.png")


def _table(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("|")]


def test_reproduce_matches_the_committed_results_and_readme(tmp_path):
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "cosim", "reproduce", "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    report = out / "paper_comparison.md"
    fresh = _table(report.read_text())
    assert len(fresh) == 6  # header, rule, four measures
    assert fresh == _table((ROOT / "results" / "paper_comparison.md").read_text())
    readme = _table((ROOT / "README.md").read_text())
    assert all(line in readme for line in fresh)
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
    assert (out / "run-load-dobc" / "result.csv").is_file()

    # one line per case as it finishes, then each figure, then the table: every path named
    lines = done.stdout.splitlines()
    assert len(lines) == len(RUNS) + len(FIGURES) + 1, done.stdout
    for i, ((scenario, controller), line) in enumerate(zip(RUNS, lines, strict=False), 1):
        assert line.startswith(f"[{i}/{len(RUNS)}] ") and "completed" in line
        assert f"wrote {out / f'run-{scenario}-{controller}'}/ (result.csv, summary.json)" in line
    assert lines[len(RUNS):] == [f"wrote {out / name}" for name in FIGURES] + [f"wrote {report}"]

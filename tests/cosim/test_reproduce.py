"""`maglev-cosim reproduce` regenerates exactly what is committed in results/ and the README."""

from pathlib import Path

from cosim.reproduce import reproduce

ROOT = Path(__file__).resolve().parents[2]


def _table(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("|")]


def test_reproduce_matches_the_committed_results_and_readme(tmp_path):
    report = reproduce(tmp_path)
    fresh = _table(report.read_text())
    assert len(fresh) == 6  # header, rule, four measures
    assert fresh == _table((ROOT / "results" / "paper_comparison.md").read_text())
    readme = _table((ROOT / "README.md").read_text())
    assert all(line in readme for line in fresh)
    for name in ("fig2_track_input.png", "fig3_gap_voltage.png", "fig4_current_velocity.png",
                 "fig5_load.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert (tmp_path / "run-load-dobc" / "result.csv").is_file()

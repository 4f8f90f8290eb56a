"""A sweep run again writes the same files: its table and figures are functions of its inputs
(what a committed example sweep needs to stay unchanged in git)."""

import json

from cosim.sweep import run_sweep

CONFIG = {"run": {"stop_s": 0.05},
          "factors": {"scenario.mass_kg": [1000.0, 1200.0], "scenario.speed_m_s": [5.0, 20.0],
                      "controller.name": ["dobc", "lqri"]},
          "figures": {"metrics": ["peak_gap_dev_m"]}}


def test_two_runs_of_a_sweep_write_the_same_table_and_figures_byte_for_byte(tmp_path, fmus):
    first, second = tmp_path / "first", tmp_path / "second"
    for out in (first, second):
        run_sweep(CONFIG, out_dir=out, workers=1, progress=None)
    written = sorted(p.relative_to(first) for p in first.rglob("*")
                     if p.is_file() and p.name != "journal.jsonl")
    assert {"sweep.csv", "sweep.parquet"} <= {str(p) for p in written}
    # the metric figure and the pass/fail map
    assert len([p for p in written if p.suffix == ".png"]) == 2
    for name in written:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    # the runs' own times stay in the journal, which is the part that differs
    rows = [json.loads(line) for line in (first / "journal.jsonl").read_text().splitlines()]
    assert len(rows) == 8 and all(row["wall_s"] > 0 for row in rows)
    assert "wall_s" not in (first / "sweep.csv").read_text().splitlines()[0]

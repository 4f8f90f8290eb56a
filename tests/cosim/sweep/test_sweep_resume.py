"""An interrupted sweep keeps its finished rows; --resume runs only the missing ones."""

import pytest

from cosim.errors import ConfigError
from cosim.sweep import run_sweep
from cosim.sweep.journal import Journal


def test_interrupted_sweep_resumes_with_only_the_missing_runs(small_config, tmp_path,
                                                              monkeypatch):
    out = tmp_path / "out"
    append = Journal.append

    def ctrl_c_after_three(self, row):  # Ctrl-C arrives just after the third row is on disk
        append(self, row)
        if len(self.read()) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(Journal, "append", ctrl_c_after_three)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(small_config, out_dir=out, workers=2, plot=False, progress=None)
    monkeypatch.undo()
    kept = Journal(out).read()
    assert len(kept) == 3  # every finished row, and only those
    assert (out / "sweep.parquet").exists()  # the partial table is written on the way out
    # A line cut short by the interruption must not cost the rows before it.
    with (out / "journal.jsonl").open("a") as f:
        f.write('{"run_id": "half a line')
    with pytest.raises(ConfigError, match="pass --resume"):
        run_sweep(small_config, out_dir=out, workers=1, plot=False, progress=None)
    resumed = run_sweep(small_config, out_dir=out, workers=2, resume=True, plot=False,
                        progress=None)
    assert resumed.resumed == len(kept) and resumed.ran == 8 - len(kept)
    assert resumed.table.num_rows == 8
    fresh = run_sweep(small_config, out_dir=tmp_path / "fresh", workers=2, plot=False,
                      progress=None)
    results = [c for c in fresh.table.column_names if c != "wall_s"]
    # Resumed and uninterrupted sweeps give the same table (journaled floats round-trip).
    assert resumed.table.select(results).equals(fresh.table.select(results))
    again = run_sweep(small_config, out_dir=out, resume=True, plot=False, progress=None)
    assert again.ran == 0  # nothing missing: no run, no worker started

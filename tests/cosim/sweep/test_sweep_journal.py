"""A journal line that is not a sweep row is skipped with a warning, never a traceback, and the
run it stood for is run again; a journal that cannot be written is one line."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim.errors import CosimError
from cosim.sweep import SweepWarning, run_sweep
from cosim.sweep.journal import Journal
from cosim.sweep.table import result_problem

ROOT = Path(__file__).resolve().parents[3]
SWEEP = """\
[run]
stop_s = 0.05
[factors]
"scenario.mass_kg" = [1000.0, 1100.0, 1200.0]
"""
CORRUPT = ["[1,2,3]", "42", '{"status":"completed"}', '{"run_id":["a"]}', "not json", "null"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory, fmus):
    folder = tmp_path_factory.mktemp("journal")
    (folder / "sweep.toml").write_text(SWEEP)
    run_sweep(folder / "sweep.toml", out_dir=folder / "out", workers=1, plot=False,
              progress=None)
    return folder


def test_each_corrupt_line_is_skipped_with_a_warning_naming_it(swept, tmp_path):
    good = (swept / "out" / "journal.jsonl").read_text().splitlines()
    path = tmp_path / "journal.jsonl"
    path.write_text("\n".join([good[0], *CORRUPT, *good[1:]]) + "\n")
    with pytest.warns(SweepWarning, match="skipped 6 line") as caught:
        rows = Journal(tmp_path).read(check=result_problem)
    assert len(rows) == 3
    message = str(caught[0].message)
    assert "line 2: a JSON list" in message and "line 3: a JSON int" in message
    assert "line 4: no run_id" in message and "and 3 more" in message


def test_a_row_of_this_sweep_with_a_missing_or_mistyped_result_is_run_again(swept, tmp_path):
    lines = (swept / "out" / "journal.jsonl").read_text().splitlines()
    damaged = [json.loads(x) for x in lines]
    del damaged[0]["peak_gap_dev_m"]
    damaged[1]["status"] = 7
    out = tmp_path / "out"
    out.mkdir()
    (out / "journal.jsonl").write_text("".join(json.dumps(r) + "\n" for r in damaged))
    with pytest.warns(SweepWarning, match=r"line 1: no peak_gap_dev_m; line 2: status is 7"):
        result = run_sweep(swept / "sweep.toml", out_dir=out, resume=True, workers=1,
                           plot=False, progress=None)
    assert (result.ran, result.resumed) == (2, 1)
    fresh = pq.read_table(swept / "out" / "sweep.parquet")
    assert result.table.equals(fresh)


@pytest.mark.parametrize("line", CORRUPT[:4])
def test_the_cli_resumes_past_a_corrupt_line_with_one_warning(swept, tmp_path, line):
    out = tmp_path / "out"
    out.mkdir()
    good = (swept / "out" / "journal.jsonl").read_text()
    (out / "journal.jsonl").write_text(good + line + "\n")
    done = subprocess.run(
        [sys.executable, "-m", "cosim", "sweep", str(swept / "sweep.toml"), "--out", str(out),
         "--resume", "--no-plot"], capture_output=True, text=True, timeout=120,
        env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    warning = [x for x in done.stderr.splitlines() if "warning" in x]
    assert len(warning) == 1 and "journal.jsonl: skipped 1 line(s)" in warning[0]
    assert "line 4" in warning[0]
    assert "3 runs (0 run now, 3 from the journal)" in done.stdout


def test_a_journal_that_cannot_be_appended_to_is_one_error(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "journal.jsonl").mkdir()  # cannot be opened for appending
    with pytest.raises(CosimError, match=r"cannot append to .*journal.jsonl.*--resume"):
        Journal(folder).append({"run_id": "x"})


def test_a_journal_that_cannot_be_read_is_one_error(tmp_path):
    (tmp_path / "journal.jsonl").mkdir()
    with pytest.raises(CosimError, match=r"cannot read .*journal.jsonl"):
        Journal(tmp_path).read()


def test_a_full_disk_keeps_every_row_appended_before_it(tmp_path, recwarn):
    import resource

    row = {"run_id": "", "error": "x" * 200}
    written = []
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4000, hard))  # EFBIG, as ENOSPC would
    journal = Journal(tmp_path)
    try:
        with pytest.raises(CosimError, match="cannot append to .*File too large"):
            for i in range(100):
                journal.append(row | {"run_id": f"r{i}"})
                written.append(f"r{i}")
        journal.close()
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert 10 < len(written) < 100
    assert list(Journal(tmp_path).read()) == written  # the row cut short is not read back
    assert not recwarn.list  # nothing left over to fail again on close
    journal.append(row | {"run_id": "after"})  # the cut line is dropped before the next row
    assert list(Journal(tmp_path).read()) == [*written, "after"]

"""A reference must cover the whole run: a truncated or thinned one fails, in both modes."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.regress.compare import MAX_GAP, compare_loose, compare_strict
from cosim.regress.runner import check_case, own_suite, update_case

CASES = own_suite().cases
CASE = "dobc-track-cs-fmi2"  # a 0–5 s run, stored every 20 ms
WORKTREE = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def run(checks):
    check = checks[CASE]
    return check.result, check.case.stored_rows(check.result), check.case.tolerances


def span():
    return CASES[CASE].span()


def both_modes(result, reference, tol):
    return (compare_strict(result, reference, tol, span()),
            compare_loose(result, reference, span()))


def test_the_span_is_what_the_case_runs():
    assert (span().start_s, span().stop_s) == (0.0, 5.0)
    assert span().interval_s == pytest.approx(0.02)
    assert CASES["plant-steps-cs-fmi2"].span().interval_s == pytest.approx(0.001)


@pytest.mark.parametrize("keep,ends", [(2, "0.02"), (134, "2.66")])
def test_a_truncated_reference_fails_in_both_modes(run, keep, ends):
    result, ref, tol = run
    short = ref[:keep]  # the header and two rows, or the rows up to t = 2.66 s
    for c in both_modes(result, short, tol):
        assert not c.passed, c.mode
        assert f"the reference ends at t = {ends} s, the run at 5 s (truncated)" in c.summary()
        # every row it still has matches: only the coverage check can catch it
        assert all(s.passed for s in c.signals)


def test_a_reference_with_rows_deleted_fails(run):
    result, ref, tol = run
    thinned = ref[::2]  # every other row: gaps of 40 ms, and the last row (5 s) is kept
    assert thinned["time"][-1] == 5.0
    for c in both_modes(result, thinned, tol):
        assert not c.passed
        assert ("the reference has no row from t = 0 to 0.04 s (2 times its 0.02 s interval, "
                f"at most {MAX_GAP:g} allowed), and 124 more such gap(s): rows are missing"
                in c.grid_problem)
    one_gone = ref[[i for i in range(len(ref)) if i != 100]]  # t = 2.00 s deleted
    c = compare_strict(result, one_gone, tol, span())
    assert "no row from t = 1.98 to 2.02 s" in c.grid_problem
    assert "more such" not in c.grid_problem


def test_a_reference_that_starts_late_or_runs_past_the_stop_fails(run):
    result, ref, tol = run
    late = compare_strict(result, ref[1:], tol, span())
    assert "the reference starts at t = 0.02 s, the run at 0 s" in late.grid_problem
    beyond = ref.copy()
    beyond["time"][-1] = 5.5  # a last row past the stop (and 25 intervals after the one before)
    c = compare_strict(result, beyond, tol, span())
    assert "the reference ends at t = 5.5 s, the run at 5 s;" in c.grid_problem


def test_the_last_row_may_be_closer_than_the_interval(run):
    result, _, tol = run
    # a run to 4.99 s: rows every 20 ms, and the last one (always kept) 10 ms after 4.98 s
    short = result[result["time"] <= 4.99 + 1e-9]
    ref = CASES[CASE].stored_rows(short)
    assert ref["time"][-1] - ref["time"][-2] == pytest.approx(0.01)
    c = compare_strict(short, ref, tol, type(span())(0.0, 4.99, span().interval_s))
    assert c.passed, c.summary()


def test_loose_mode_fails_a_result_that_ended_early(run):
    result, ref, tol = run
    c = compare_loose(result[result["time"] <= 3.0], ref, span())
    assert not c.passed
    assert "the result covers 0 to 3 s, the reference 0 to 5 s: a run that ended early" in (
        c.grid_problem)


def test_rows_that_disagree_with_their_own_opt_fail_the_case(reference_dir, tmp_path):
    folder = tmp_path / CASE
    shutil.copytree(reference_dir / CASE, folder)
    csv, opt = folder / f"{CASE}_ref.csv", folder / f"{CASE}_ref.opt"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:135]) + "\n")  # up to t = 2.66 s; the .opt still says 5 s
    check = check_case(CASES[CASE], tmp_path)
    assert not check.passed and not check.problems  # the options agree with the case...
    assert "ends at t = 2.66 s, the run at 5 s (truncated)" in check.summary()  # the rows don't
    opt.write_text(opt.read_text().replace("StopTime, 5.0", "StopTime, 2.66"))
    check = check_case(CASES[CASE], tmp_path)  # the .opt edited to match the short file
    assert not check.passed
    assert "reference StopTime is 2.66, the case uses 5" in check.summary()
    assert "(truncated)" in check.summary()


def test_update_says_a_truncated_old_reference_changed(reference_dir, tmp_path):
    case = CASES["lqr-load-cs-fmi2"]
    folder = tmp_path / case.name
    shutil.copytree(reference_dir / case.name, folder)
    csv = folder / f"{case.name}_ref.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:3]) + "\n")
    u = update_case(case, tmp_path)
    assert u.status == "changed"
    assert "the reference ends at t = 0.02 s, the run at 5 s (truncated)" in u.detail
    assert len(csv.read_text().splitlines()) == 252  # rewritten whole


def regress_cli(*argv):
    env = {**os.environ, "PYTHONPATH": str(WORKTREE)}
    return subprocess.run([sys.executable, "-m", "cosim", "regress", *argv], capture_output=True,
                          text=True, env=env, cwd=WORKTREE, timeout=300)


@pytest.mark.parametrize("mode", [[], ["--loose"]])
def test_the_cli_fails_a_truncated_reference(fmus, reference_dir, tmp_path, mode):
    shutil.copytree(reference_dir / CASE, tmp_path / CASE)
    csv = tmp_path / CASE / f"{CASE}_ref.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:3]) + "\n")  # header and two rows
    p = regress_cli("--reference", str(tmp_path), "--case", CASE, *mode)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    assert "FAIL: the reference ends at t = 0.02 s, the run at 5 s (truncated)" in p.stdout
    assert "0 of 1 cases pass; failing: dobc-track-cs-fmi2" in p.stdout


def test_update_says_an_edited_or_unreadable_old_reference_changed(reference_dir, tmp_path):
    case = CASES["lqr-load-cs-fmi2"]
    folder = tmp_path / case.name
    shutil.copytree(reference_dir / case.name, folder)
    opt = folder / f"{case.name}_ref.opt"
    opt.write_text(opt.read_text().replace("RelTol, 1e-10", "RelTol, 1e-08"))
    u = update_case(case, tmp_path)  # the series is bit for bit the same: not "unchanged"
    assert (u.status, u.detail) == ("changed", "options changed: RelTol 1e-08 → 1e-10")
    csv = folder / f"{case.name}_ref.csv"
    csv.write_bytes(csv.read_text().encode("utf-16"))
    u = update_case(case, tmp_path)  # there was a reference, if unreadable: not "new"
    assert u.status == "changed"
    assert u.detail.startswith("251 rows replace an unreadable reference: ")
    assert "saved as UTF-16" in u.detail

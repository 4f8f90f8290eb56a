"""The strict comparator catches the regressions the cross-check band test cannot see."""

import numpy as np
import pytest
from fmpy.util import validate_result
from numpy.lib import recfunctions as rfn

from cosim.regress.compare import compare_loose, compare_strict
from cosim.regress.runner import check_case, own_suite

CASES = own_suite().cases
CASE = "dobc-track-cs-fmi2"
SPAN = CASES[CASE].span()  # 0 to 5 s, stored every 20 ms


@pytest.fixture(scope="module")
def run(checks):
    """The full-rate result of the case, and its tolerances."""
    check = checks[CASE]
    return check.result, check.case.tolerances


def reference_from(data):
    return CASES[CASE].stored_rows(data)


def test_a_result_against_its_own_rows_passes_with_zero_error(run):
    result, tol = run
    c = compare_strict(result, reference_from(result), tol, SPAN)
    assert c.passed
    assert max(s.worst_error for s in c.signals) == 0.0  # the same numbers, sample for sample


def test_a_one_step_delay_fails_strict_but_passes_the_band_test(run):
    result, tol = run
    delayed = result.copy()
    for name in result.dtype.names[1:]:
        delayed[name][1:] = result[name][:-1]  # each value one communication step late
    ref = reference_from(delayed)
    strict = compare_strict(result, ref, tol, SPAN)
    assert not strict.passed
    gap = next(s for s in strict.signals if s.signal == "gap")
    # One step of gap motion (≥ 1.2e-5 m on this case) against a 2e-7 m tolerance: ≥ 50 times.
    assert gap.ratio > 50
    assert strict.first_failure().first_fail_s <= 0.1  # the track input starts at once
    loose = compare_loose(result, ref, SPAN)
    assert loose.passed  # the band is 20 samples wide: a 1-sample shift stays inside
    assert validate_result(result, ref) < 0.1  # FMPy's own verdict: "passed"


@pytest.mark.parametrize("gain", [1.01, 1.05])
def test_a_gain_error_on_the_deviation_fails_strict_but_passes_the_band_test(run, gain):
    result, tol = run
    ref = reference_from(result).copy()
    ref["gap_dev"] *= gain
    strict = compare_strict(result, ref, tol, SPAN)
    assert [s.signal for s in strict.failures] == ["gap_dev"]
    # 1 % of a 5.7 mm peak is 57 µm, against 0.2 µm: the verdict is not marginal.
    assert strict.failures[0].ratio > 100
    assert compare_loose(result, ref, SPAN).passed  # the band is 10 % of the range: 5 % fits in it
    assert validate_result(result, ref) < 0.1


def test_a_missing_column_fails_strict_but_is_skipped_by_the_band_test(run):
    result, tol = run
    ref = reference_from(result)
    without = rfn.drop_fields(result, "u_coil", usemask=False)
    strict = compare_strict(without, ref, tol, SPAN)
    assert not strict.passed
    assert strict.first_failure().signal == "u_coil"
    assert "missing from the result" in strict.summary()
    assert compare_loose(without, ref, SPAN).passed
    assert validate_result(without, ref) == 0  # FMPy compares the result's columns only


def test_first_failing_time_and_worst_error_are_reported(run):
    result, tol = run
    ref = reference_from(result).copy()
    late = ref["time"] >= 2.0
    ref["current"][late] += 1e-3 * np.linspace(1.0, 2.0, late.sum())  # ten tolerances and up
    c = compare_strict(result, ref, tol, SPAN)
    (s,) = c.failures
    assert s.signal == "current"
    assert s.first_fail_s == pytest.approx(2.0, abs=1e-12)
    assert s.worst_error == pytest.approx(2e-3, rel=1e-9)  # the largest offset, at the end
    assert s.worst_time_s == pytest.approx(5.0)


def test_a_run_that_ends_early_fails_with_the_time_it_reached(run):
    result, tol = run
    short = result[result["time"] <= 3.0]
    c = compare_strict(short, reference_from(result), tol, SPAN)
    assert not c.passed
    assert "no sample at t = 3.02 s" in c.grid_problem


def test_a_one_percent_controller_gain_change_fails_against_the_reference(reference_dir):
    base = CASES[CASE]
    changed = type(base)(**{**base.__dict__, "run_options": {"observer_gain": 15.0 * 1.01}})
    strict = check_case(changed, reference_dir)
    assert not strict.passed
    gap = next(s for s in strict.comparison.signals if s.signal == "gap")
    assert gap.ratio > 10  # a 1 % observer gain moves the gap by far more than 0.2 µm
    loose = check_case(changed, reference_dir, mode="loose")
    assert loose.passed  # the band test cannot tell the two controllers apart

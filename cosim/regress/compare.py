"""Result against reference: the strict per-sample comparator, and the cross-check band test.

Strict (the default): every reference time must be a time of the result (the master's grid is
t0 + k·h, so times match to rounding); there, signal by signal,

    |result − reference| ≤ atol + rtol·|reference|

Every column of either side must be in the other. The band test of the FMI cross-check
(`fmpy.util.validate_result`) is offered as the loose mode: it passes a signal when fewer than
10 % of its samples leave a band 10 % of the signal's range wide and 20 resampled points long,
so a one-step delay, a 5 % gain error or a missing column all pass it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from fmpy.util import validate_signal

from cosim.errors import ConfigError

MODES = ("strict", "loose")
LOOSE_MAX_OUTSIDE = 0.1  # the cross-check rule: "passed" below 10 % of samples outside the band


@dataclass(frozen=True)
class Tolerance:
    """Allowed error of one signal at a sample: atol + rtol·|reference| (atol in SI units)."""

    atol: float
    rtol: float = 0.0

    def allowed(self, reference: np.ndarray) -> np.ndarray:
        return self.atol + self.rtol * np.abs(reference)


@dataclass
class SignalCheck:
    """One signal's verdict. Strict: errors in the signal's unit. Loose: fractions of samples.

    worst_error and tolerance are taken at the sample where error/tolerance is largest.
    """

    signal: str
    passed: bool
    worst_error: float = math.nan
    tolerance: float = math.nan
    worst_time_s: float = math.nan
    first_fail_s: float | None = None
    failed_samples: int = 0
    samples: int = 0
    note: str = ""
    band_test: bool = False  # loose mode: worst_error is the fraction of samples outside

    @property
    def ratio(self) -> float:
        """worst_error / tolerance: below 1 passes; the margin is its inverse."""
        return self.worst_error / self.tolerance if self.tolerance > 0 else math.inf

    def describe(self) -> str:
        if self.note:
            return f"{self.signal}: {self.note}"
        if self.band_test:
            return (f"{self.signal}: {'passes' if self.passed else 'fails'}, "
                    f"{self.worst_error:.1%} of its samples outside the cross-check band "
                    f"(fails from {self.tolerance:.0%})")
        if self.passed:
            return (f"{self.signal}: passes, worst error {self.worst_error:.3g} at "
                    f"t = {self.worst_time_s:.6g} s ({self.ratio:.2g} of its tolerance)")
        return (f"{self.signal}: fails first at t = {self.first_fail_s:.6g} s; worst error "
                f"{self.worst_error:.3g} > {self.tolerance:.3g} at t = {self.worst_time_s:.6g} s "
                f"({self.failed_samples} of {self.samples} samples fail)")


@dataclass
class Comparison:
    """Every signal's verdict, and any problem of the time grid itself."""

    mode: str
    signals: list[SignalCheck]
    grid_problem: str = ""

    @property
    def passed(self) -> bool:
        return not self.grid_problem and all(s.passed for s in self.signals)

    @property
    def failures(self) -> list[SignalCheck]:
        return [s for s in self.signals if not s.passed]

    def first_failure(self) -> SignalCheck | None:
        """The failing signal that fails earliest (a missing column counts as time −∞)."""
        failing = self.failures
        if not failing:
            return None
        return min(failing, key=lambda s: -math.inf if s.first_fail_s is None else s.first_fail_s)

    def summary(self) -> str:
        if self.passed:
            worst = max(self.signals, key=lambda s: s.ratio, default=None)
            return "passes" + (f"; closest: {worst.describe()}" if worst else "")
        parts = [self.grid_problem] if self.grid_problem else []
        first = self.first_failure()
        if first is not None:
            parts.append(first.describe())
            others = [s.signal for s in self.failures if s is not first]
            if others:
                parts.append(f"also failing: {', '.join(others)}")
        return "; ".join(parts)


def _columns(table: np.ndarray) -> list[str]:
    return list(table.dtype.names[1:])


def _missing(result: np.ndarray, reference: np.ndarray) -> list[SignalCheck]:
    res, ref = _columns(result), _columns(reference)
    checks = [SignalCheck(name, False, note="missing from the result") for name in ref
              if name not in res]
    checks += [SignalCheck(name, False, note="not in the reference (new signal? refresh the "
                           "references with --update)") for name in res if name not in ref]
    return checks


def align(t_result: np.ndarray, t_reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index into the result for each reference time, and which reference times it has."""
    j = np.clip(np.searchsorted(t_result, t_reference), 1, max(len(t_result) - 1, 1))
    j = np.where(np.abs(t_result[j - 1] - t_reference) <= np.abs(t_result[j] - t_reference),
                 j - 1, j)
    matched = np.abs(t_result[j] - t_reference) <= 1e-9 * np.maximum(1.0, np.abs(t_reference))
    return j, matched


def compare_strict(result: np.ndarray, reference: np.ndarray,
                   tolerances: Mapping[str, Tolerance]) -> Comparison:
    """Sample by sample at the reference's times; see the module docstring for the rule."""
    t_res, t_ref = result["time"], reference["time"]
    if len(t_res) == 0:
        return Comparison("strict", _missing(result, reference), "the result is empty")
    j, matched = align(t_res, t_ref)
    grid_problem = ""
    if not matched.all():
        t_miss = t_ref[~matched][0]
        grid_problem = (f"the result has no sample at t = {t_miss:.6g} s (it covers "
                        f"{t_res[0]:.6g} to {t_res[-1]:.6g} s): a different step or a run "
                        "that ended early")
    checks = _missing(result, reference)
    t = t_ref[matched]
    for name in _columns(reference):
        if name not in result.dtype.names:
            continue
        if name not in tolerances:
            raise ConfigError(f"no tolerance for signal {name!r}: add one to the case's "
                              "tolerances (cosim/regress/tolerances.py)")
        ref = reference[name][matched]
        error = np.abs(result[name][j[matched]] - ref)
        error = np.where(np.isnan(error), np.inf, error)
        allowed = tolerances[name].allowed(ref)
        fails = error > allowed
        k = int(np.argmax(error / allowed)) if len(error) else 0
        checks.append(SignalCheck(
            signal=name, passed=not fails.any(),
            worst_error=float(error[k]) if len(error) else math.nan,
            tolerance=float(allowed[k]) if len(error) else math.nan,
            worst_time_s=float(t[k]) if len(error) else math.nan,
            first_fail_s=float(t[fails][0]) if fails.any() else None,
            failed_samples=int(fails.sum()), samples=len(error),
        ))
    return Comparison("strict", _sorted(checks, reference, result), grid_problem)


def compare_loose(result: np.ndarray, reference: np.ndarray) -> Comparison:
    """The FMI cross-check band test, signal by signal (what `validate_result` does for all)."""
    checks = []
    t_res = result["time"]
    t_ref = np.array(reference["time"])  # validate_signal nudges duplicate times in place
    for name in _columns(reference):
        if name not in result.dtype.names:
            # validate_result compares the result's columns only: it does not see this one
            checks.append(SignalCheck(name, True, note="not compared (absent from the result; "
                                      "the band test skips it)"))
            continue
        _, _, _, outside = validate_signal(t=t_res, y=result[name], t_ref=t_ref,
                                           y_ref=reference[name])
        fraction = float(np.mean(outside)) if len(outside) else 1.0
        fails = bool(fraction >= LOOSE_MAX_OUTSIDE)
        checks.append(SignalCheck(
            signal=name, passed=not fails, worst_error=fraction, tolerance=LOOSE_MAX_OUTSIDE,
            worst_time_s=math.nan,
            first_fail_s=float(t_res[outside][0]) if fails else None,
            failed_samples=int(np.sum(outside)), samples=len(outside), band_test=True,
        ))
    return Comparison("loose", _sorted(checks, reference, result))


def compare(result: np.ndarray, reference: np.ndarray, tolerances: Mapping[str, Tolerance],
            mode: str = "strict") -> Comparison:
    """Compare in the given mode ("strict" or "loose")."""
    if mode == "strict":
        return compare_strict(result, reference, tolerances)
    if mode == "loose":
        return compare_loose(result, reference)
    raise ConfigError(f"unknown comparison mode {mode!r}: choose one of {', '.join(MODES)}")


def _sorted(checks: list[SignalCheck], reference: np.ndarray,
            result: np.ndarray) -> list[SignalCheck]:
    order: dict[str, int] = {}
    for i, name in enumerate(_columns(reference) + _columns(result)):
        order.setdefault(name, i)
    return sorted(checks, key=lambda s: order[s.signal])

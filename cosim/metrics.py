"""Performance measures of a run, the paper's Table II limits, and the verdicts on them.

`REGISTRY` is the one list of the metrics: each one's name, unit, labels, definition, Table II
limit and which scenarios its check applies to. The sweep table's columns, the sweep figures'
axis labels, the printed summary of `maglev-cosim run` and the README's table of metrics are
made from it (tests/cosim/test_registries.py checks the README against it).

| metric               | unit | definition                                                    |
|----------------------|------|---------------------------------------------------------------|
| peak_gap_dev_m       | m    | max |gap − Go|                                               |
| peak_u_coil_V        | V    | max |V_coil − Vo|                                            |
| settling_time_s      | s    | last time |gap − Go| exceeds 2 % of its peak, from scenario start |
| steady_state_error_m | m    | gap − Go at the end of the run                                |
| rms_gap_dev_m        | m    | RMS of gap − Go                                               |
| rms_accel_m_s2       | m/s² | RMS of the magnet's vertical acceleration (ride quality)      |

A check is `pass`, `FAIL` or `n/a` ("pass" True, False or None in `table_ii_checks`): settling
and steady state apply only to a scenario whose disturbance ends, so that the loop can settle
(cosim.scenarios, `ScenarioKind.settles`); a run whose gap is still outside the settling band
at its stop time has not settled, and fails settling whatever time it reports.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

SETTLING_BAND = 0.02  # settling: within 2 % of the peak deviation
NOT_SETTLED = "not settled by the stop time"  # the note of a settling check that fails so


def _always(scenario: str) -> bool:
    return True


def _settling_scenarios(scenario: str) -> bool:
    """Whether the scenario's disturbance ends, so that the loop can settle."""
    from cosim.scenarios import settles

    return settles(scenario)


@dataclass(frozen=True)
class Metric:
    """One performance measure of a run: what it is called, measured in, and judged by."""

    name: str  # its key in summary.json, the sweep table and `RunResult.metrics`
    unit: str  # SI, as stored
    definition: str  # one line, for the docs
    label: str  # the printed summary's words ("peak gap deviation 5.281 mm")
    axis: str  # a figure's axis label, without the unit
    scale: float = 1.0  # from the SI value to the shown one
    shown_unit: str = ""  # the unit shown (default: the SI unit)
    shown_format: str = ".3f"
    # Table II's limit from the design's Go, Io, Rc; None: the metric has no check
    limit: Callable[[float, float, float], float] | None = None
    applies_to: Callable[[str], bool] = _always  # scenario name → whether the check applies

    @property
    def display_unit(self) -> str:
        return self.shown_unit or self.unit

    @property
    def axis_label(self) -> str:
        return f"{self.axis} [{self.display_unit}]"

    def shown(self, value: float) -> str:
        """The value as the printed summary shows it, with its unit."""
        return f"{value * self.scale:{self.shown_format}} {self.display_unit}"


REGISTRY: dict[str, Metric] = {m.name: m for m in (
    Metric("peak_gap_dev_m", "m", "max |gap − Go|", "peak gap deviation",
           "peak air-gap deviation", 1e3, "mm",
           limit=lambda Go, Io, Rc: 0.0075),  # Table II: maximum air gap deviation 0.0075 m
    Metric("peak_u_coil_V", "V", "max |V_coil − Vo|", "peak voltage deviation",
           "peak coil voltage deviation", shown_format=".2f",
           limit=lambda Go, Io, Rc: 3 * Io * Rc),  # Table II: 300 V = 3·Io·Rc
    Metric("settling_time_s", "s",
           "last time |gap − Go| exceeds 2 % of its peak, from scenario start", "settling",
           "settling time", limit=lambda Go, Io, Rc: 3.0,  # Table II: settling time ≤ 3 s
           applies_to=_settling_scenarios),
    Metric("steady_state_error_m", "m", "gap − Go at the end of the run", "steady-state error",
           "steady-state gap error", 1e3, "mm", ".2e",
           # Table II: zero (judged within the settling band)
           limit=lambda Go, Io, Rc: 0.0, applies_to=_settling_scenarios),
    Metric("rms_gap_dev_m", "m", "RMS of gap − Go", "RMS gap deviation", "RMS gap deviation",
           1e3, "mm"),
    Metric("rms_accel_m_s2", "m/s²", "RMS of the magnet's vertical acceleration (ride quality)",
           "RMS acceleration", "RMS vertical acceleration"),
)}
METRICS = tuple(REGISTRY)
CHECKS = tuple(name for name, m in REGISTRY.items() if m.limit is not None)  # Table II's


def table_ii_limits(Go: float, Io: float, Rc: float) -> dict[str, float]:
    """Table II of the paper, in SI."""
    return {name: REGISTRY[name].limit(Go, Io, Rc) for name in CHECKS}


def applies(metric: str, scenario: str) -> bool:
    """Whether the metric's check (and its line in the printed summary) means anything for
    this scenario."""
    return REGISTRY[metric].applies_to(scenario)


class MetricsStream:
    """The metrics of a run, fed its communication steps in consecutive stretches.

    The master feeds every step, whatever it records, from a buffer of one chunk: the state
    here is a few numbers, so memory does not grow with the run. Each metric is the table's
    definition over all steps fed; fed everything at once it is `compute_metrics`.

    Settling time needs the final peak P, unknown until the end: the last k with
    |d_k| > 2 %·P. Keep the running peak and the last k above 2 % of it. When a later stretch
    raises the peak, its own maximum is above 2 % of the new peak, so the last step above the
    new band lies in that stretch or after it: what came before never matters again.
    """

    def __init__(self, scenario_start_s: float) -> None:
        self.scenario_start_s = scenario_start_s
        # (steps fed, peak |d|, time of the last |d| > band·peak, peak |u|, Σd², last d, Σa²,
        #  count of a, last time, last velocity): one tuple, replaced whole, so that a Ctrl-C
        #  inside `update` leaves the state of the stretches before it, never half of one
        self._state = (0, 0.0, None, 0.0, 0.0, 0.0, 0.0, 0, None, None)

    @property
    def steps(self) -> int:
        """How many steps have been fed."""
        return self._state[0]

    def update(self, time_s: np.ndarray, gap_dev_m: np.ndarray, u_coil_V: np.ndarray,
               velocity_m_s: np.ndarray) -> None:
        """The next len(time_s) steps (the 1-D arrays of one stretch, in time order)."""
        n = len(time_s)
        if n == 0:
            return
        steps, peak, outside_s, peak_u, sum_d2, _, sum_a2, n_a, t_last, v_last = self._state
        size = np.abs(gap_dev_m)
        peak = max(peak, float(size.max()))
        above = size > SETTLING_BAND * peak
        if above.any():
            outside_s = float(time_s[n - 1 - int(np.argmax(above[::-1]))])
        if t_last is not None:  # the acceleration across the boundary with the last stretch
            time_s = np.concatenate(([t_last], time_s))
            velocity_m_s = np.concatenate(([v_last], velocity_m_s))
        accel = np.diff(velocity_m_s) / np.diff(time_s)
        self._state = (
            steps + n, peak, outside_s, max(peak_u, float(np.abs(u_coil_V).max())),
            sum_d2 + float(np.dot(gap_dev_m, gap_dev_m)), float(gap_dev_m[-1]),
            sum_a2 + float(np.dot(accel, accel)), n_a + len(accel),
            float(time_s[-1]), float(velocity_m_s[-1]),
        )

    def result(self) -> dict[str, float]:
        """The metrics of the steps fed; NaN for every metric when none was (no data)."""
        steps, peak, outside_s, peak_u, sum_d2, last_d, sum_a2, n_a, _, _ = self._state
        if steps == 0:
            return dict.fromkeys(METRICS, float("nan"))
        settling = 0.0 if peak == 0.0 or outside_s is None else max(
            0.0, outside_s - self.scenario_start_s)
        return {
            "peak_gap_dev_m": peak,
            "peak_u_coil_V": peak_u,
            "settling_time_s": settling,
            "steady_state_error_m": last_d,
            "rms_gap_dev_m": float(np.sqrt(sum_d2 / steps)),
            "rms_accel_m_s2": float(np.sqrt(sum_a2 / n_a)) if n_a else 0.0,
        }


def compute_metrics(
    time_s: np.ndarray, gap_dev_m: np.ndarray, u_coil_V: np.ndarray, velocity_m_s: np.ndarray,
    scenario_start_s: float,
) -> dict[str, float]:
    """The metrics of a whole series at once (every row a step), as the table defines them;
    a run computes them with `MetricsStream` from every step, whatever it records."""
    if len(time_s) == 0:
        return dict.fromkeys(METRICS, float("nan"))
    peak = float(np.max(np.abs(gap_dev_m)))
    outside = np.nonzero(np.abs(gap_dev_m) > SETTLING_BAND * peak)[0]
    if peak == 0.0 or len(outside) == 0:
        settling = 0.0
    else:
        settling = max(0.0, float(time_s[outside[-1]]) - scenario_start_s)
    accel = np.diff(velocity_m_s) / np.diff(time_s) if len(time_s) > 1 else np.zeros(1)
    return {
        "peak_gap_dev_m": peak,
        "peak_u_coil_V": float(np.max(np.abs(u_coil_V))),
        "settling_time_s": settling,
        "steady_state_error_m": float(gap_dev_m[-1]),
        "rms_gap_dev_m": float(np.sqrt(np.mean(gap_dev_m**2))),
        "rms_accel_m_s2": float(np.sqrt(np.mean(accel**2))),
    }


def settled(metrics: dict[str, float]) -> bool:
    """Whether the gap is inside the settling band at the end of the run: if not, the settling
    time is only when the run stopped."""
    return abs(metrics["steady_state_error_m"]) <= SETTLING_BAND * metrics["peak_gap_dev_m"]


def table_ii_checks(metrics: dict[str, float], limits: dict[str, float],
                    scenario: str) -> dict[str, dict]:
    """Each Table II limit with the measured value and pass (True), FAIL (False) or n/a (None,
    with a note: the check does not apply to this scenario).

    "Zero steady-state error" is judged with the settling band: the final deviation must be
    within 2 % of the peak, the same band the settling time uses. A run that has not settled
    by its stop time fails settling (note "not settled").
    """
    checks = {}
    for key in CHECKS:
        if key == "steady_state_error_m":
            tolerance = SETTLING_BAND * metrics["peak_gap_dev_m"]
            check = {"limit": limits[key], "tolerance": tolerance, "value": metrics[key],
                     "pass": bool(abs(metrics[key]) <= tolerance)}
        else:
            check = {"limit": limits[key], "value": metrics[key],
                     "pass": bool(metrics[key] <= limits[key])}
        if not applies(key, scenario):
            check["pass"] = None
            check["note"] = (f"does not apply to the {scenario} scenario, which has no end "
                             "to settle after")
        elif (key == "settling_time_s" and not np.isnan(metrics[key])
              and not settled(metrics)):  # its time is only where the run stopped
            check["pass"] = False
            check["note"] = NOT_SETTLED
        checks[key] = check
    return checks


def verdict(check: dict) -> str:
    """A check's verdict as printed: pass, FAIL or n/a."""
    return "n/a" if check["pass"] is None else "pass" if check["pass"] else "FAIL"

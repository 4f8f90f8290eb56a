"""Performance measures of a run, and the paper's Table II limits.

| metric               | unit | definition                                                    |
|----------------------|------|---------------------------------------------------------------|
| peak_gap_dev_m       | m    | max |gap − Go|                                               |
| peak_u_coil_V        | V    | max |V_coil − Vo|                                            |
| settling_time_s      | s    | last time |gap − Go| exceeds 2 % of its peak, from scenario start |
| steady_state_error_m | m    | gap − Go at the end of the run                                |
| rms_gap_dev_m        | m    | RMS of gap − Go                                               |
| rms_accel_m_s2       | m/s² | RMS of the magnet's vertical acceleration (ride quality)      |
"""

from __future__ import annotations

import numpy as np

SETTLING_BAND = 0.02  # settling: within 2 % of the peak deviation


def table_ii_limits(Go: float, Io: float, Rc: float) -> dict[str, float]:
    """Table II of the paper, in SI."""
    return {
        "peak_gap_dev_m": 0.0075,  # Table II: maximum air gap deviation 0.0075 m
        "peak_u_coil_V": 3 * Io * Rc,  # Table II: 300 V = 3·Io·Rc
        "settling_time_s": 3.0,  # Table II: settling time ≤ 3 s
        "steady_state_error_m": 0.0,  # Table II: zero (judged within the settling band)
    }


def compute_metrics(
    time_s: np.ndarray, gap_dev_m: np.ndarray, u_coil_V: np.ndarray, velocity_m_s: np.ndarray,
    scenario_start_s: float,
) -> dict[str, float]:
    peak = float(np.max(np.abs(gap_dev_m))) if len(gap_dev_m) else 0.0
    outside = np.nonzero(np.abs(gap_dev_m) > SETTLING_BAND * peak)[0]
    if peak == 0.0 or len(outside) == 0:
        settling = 0.0
    else:
        settling = max(0.0, float(time_s[outside[-1]]) - scenario_start_s)
    accel = np.diff(velocity_m_s) / np.diff(time_s) if len(time_s) > 1 else np.zeros(1)
    return {
        "peak_gap_dev_m": peak,
        "peak_u_coil_V": float(np.max(np.abs(u_coil_V))) if len(u_coil_V) else 0.0,
        "settling_time_s": settling,
        "steady_state_error_m": float(gap_dev_m[-1]) if len(gap_dev_m) else 0.0,
        "rms_gap_dev_m": float(np.sqrt(np.mean(gap_dev_m**2))) if len(gap_dev_m) else 0.0,
        "rms_accel_m_s2": float(np.sqrt(np.mean(accel**2))),
    }


def table_ii_checks(metrics: dict[str, float], limits: dict[str, float]) -> dict[str, dict]:
    """Each Table II limit with the measured value and pass/fail.

    "Zero steady-state error" is judged with the settling band: the final deviation must be
    within 2 % of the peak, the same band the settling time uses.
    """
    steady_state_tolerance_m = SETTLING_BAND * metrics["peak_gap_dev_m"]
    checks = {}
    for key in ("peak_gap_dev_m", "peak_u_coil_V", "settling_time_s"):
        checks[key] = {"limit": limits[key], "value": metrics[key],
                       "pass": bool(metrics[key] <= limits[key])}
    sse = abs(metrics["steady_state_error_m"])
    checks["steady_state_error_m"] = {
        "limit": limits["steady_state_error_m"], "tolerance": steady_state_tolerance_m,
        "value": metrics["steady_state_error_m"], "pass": bool(sse <= steady_state_tolerance_m),
    }
    return checks

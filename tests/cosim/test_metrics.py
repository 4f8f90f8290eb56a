"""The metrics fed in stretches (as the master does, chunk by chunk) are those of the whole run.

`compute_metrics` is the table's definition applied to a whole series at once; `MetricsStream`
must give the same numbers from any split into consecutive stretches: the peaks, settling time
and final error exactly, the RMS values to the last bits (the sums are added in another order).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.metrics import METRICS, MetricsStream, compute_metrics

EXACT = ("peak_gap_dev_m", "peak_u_coil_V", "settling_time_s", "steady_state_error_m")
RMS_RTOL = 1e-13  # a few hundred ulps: Σx² per stretch then added, against one pairwise sum


def streamed(t, d, u, v, splits, scenario_start_s=0.0) -> dict[str, float]:
    stream = MetricsStream(scenario_start_s)
    edges = [0, *sorted(set(splits)), len(t)]
    for a, b in zip(edges, edges[1:], strict=False):
        stream.update(t[a:b], d[a:b], u[a:b], v[a:b])
    assert stream.steps == len(t)
    return stream.result()


def assert_same(got: dict, want: dict) -> None:
    assert set(got) == set(want) == set(METRICS)
    for key in EXACT:
        assert got[key] == want[key], key
    for key in ("rms_gap_dev_m", "rms_accel_m_s2"):
        assert got[key] == pytest.approx(want[key], rel=RMS_RTOL, abs=0.0), key


def series(d: np.ndarray, step_s: float = 1e-3):
    t = 0.25 + step_s * np.arange(len(d))
    rng = np.random.default_rng(len(d))
    return t, d, rng.normal(0.0, 30.0, len(d)), np.cumsum(rng.normal(0.0, 1e-3, len(d)))


@pytest.mark.parametrize("shape", ["decaying", "later peak", "zero", "one step", "oscillating"])
def test_a_stream_split_anywhere_gives_the_whole_series_metrics(shape):
    k = np.arange(20_000, dtype=float)
    d = {
        # every step is a suffix maximum: a stack of them would hold the whole run
        "decaying": 6e-3 * np.exp(-k / 3000),
        # the band rises at k = 15 000, after 14 999 steps already above the old band
        "later peak": np.where(k < 15_000, 1e-3 * np.cos(k / 50),
                               8e-3 * np.exp(-np.maximum(k - 15_000, 0.0) / 500)),
        "zero": np.zeros_like(k),
        "one step": np.array([3e-3]),
        "oscillating": 5e-3 * np.exp(-k / 4000) * np.sin(k / 30),
    }[shape]
    t, d, u, v = series(d)
    want = compute_metrics(t, d, u, v, 0.5)
    for splits in ([], [1], [4096, 8192, 12288, 16384], list(range(0, len(t), 997)),
                   [len(t) - 1]):
        assert_same(streamed(t, d, u, v, [s for s in splits if 0 < s < len(t)], 0.5), want)
    if shape == "later peak":  # the band of the new peak: 2 % of 8 mm, crossed ~2 s after it
        assert want["settling_time_s"] == pytest.approx(0.25 + 15 + 500e-3 * np.log(50) - 0.5,
                                                        abs=2e-3)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(values=st.lists(st.floats(-1e-2, 1e-2, allow_subnormal=False), min_size=1,
                       max_size=300),
       splits=st.lists(st.integers(1, 299), max_size=12))
def test_any_series_and_any_split(values, splits):
    t, d, u, v = series(np.array(values))
    splits = [s for s in splits if s < len(t)]
    assert_same(streamed(t, d, u, v, splits), compute_metrics(t, d, u, v, 0.0))


def test_no_step_is_no_metric():
    empty = np.zeros(0)
    for metrics in (MetricsStream(0.0).result(), compute_metrics(empty, empty, empty, empty, 0)):
        assert set(metrics) == set(METRICS) and all(math.isnan(v) for v in metrics.values())

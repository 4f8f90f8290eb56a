"""What a sweep refuses or warns about before it starts: its size, its workers, its scheduler."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.sweep import SweepWarning, parse_config, run_sweep, runner
from cosim.sweep.cases import SECONDS_PER_RUN, SECONDS_PER_STEP, estimate

ROOT = Path(__file__).resolve().parents[3]
GRID = """\
[factors]
"scenario.mass_kg" = [{masses}]
"scenario.speed_m_s" = [{speeds}]
"""
HUGE_SAMPLE = """\
[run]
stop_s = 0.05
[factors]
"plant.Rc" = {distribution = "uniform", low = 8.0, high = 12.0}
[sampling]
count = 100000000000
"""


def cli(tmp_path: Path, config: str, *options: str) -> subprocess.CompletedProcess:
    (tmp_path / "sweep.toml").write_text(config)
    return subprocess.run(
        [sys.executable, "-m", "cosim", "sweep", "sweep.toml", "--out", "out", "--no-plot",
         *options], capture_output=True, text=True, cwd=tmp_path, timeout=120,
        env=os.environ | {"PYTHONPATH": str(ROOT)})


def grid(n: int, m: int) -> str:
    return GRID.format(masses=", ".join(f"{1000.0 + i * 0.1}" for i in range(n)),
                       speeds=", ".join(f"{1.0 + i * 0.01}" for i in range(m)))


def test_the_estimate_counts_runs_steps_and_the_slowest_interface():
    config = parse_config({"run": {"stop_s": 2.0},
                           "factors": {"run.step_s": [1e-3, 2e-3],
                                       "run.interface": ["cs", "me"]}})
    size = estimate(config)
    assert (size.runs, size.steps) == (4, 2001)  # the longest run: 2 s of 1 ms steps
    assert size.core_s == pytest.approx(4 * (2001 * SECONDS_PER_STEP["me"] + SECONDS_PER_RUN))
    sampled = parse_config({"factors": {"run.stop_s": {"distribution": "uniform", "low": 1.0,
                                                       "high": 3.0}},
                            "sampling": {"count": 10}})
    assert estimate(sampled).steps == 3001  # up to the distribution's high end


def test_a_million_run_grid_asks_for_yes_and_says_its_size(tmp_path):
    done = cli(tmp_path, grid(1000, 1000))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "1,000,000 runs of up to 5,001 steps" in lines[0] and "pass --yes" in lines[0]
    assert not (tmp_path / "out" / "journal.jsonl").exists()


def test_a_sweep_larger_than_the_machine_is_refused_even_with_yes(tmp_path):
    # 1e11 samples would be 745 GiB of numbers before the first run
    done = cli(tmp_path, HUGE_SAMPLE, "--yes")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "100,000,000,000 runs" in done.stderr and "more than this machine's" in done.stderr
    assert "split the sweep" in done.stderr


def test_yes_starts_a_sweep_above_the_limit(tmp_path, fmus, monkeypatch):
    monkeypatch.setattr(runner, "LIMIT_CORE_S", 1e-3)  # two 0.05 s runs are then "large"
    config = {"run": {"stop_s": 0.05}, "factors": {"scenario.mass_kg": [1000.0, 1100.0]}}
    with pytest.raises(ConfigError, match=r"2 runs of up to 51 steps.*pass --yes"):
        run_sweep(config, out_dir=tmp_path / "a", workers=1, plot=False, progress=None)
    result = run_sweep(config, out_dir=tmp_path / "a", workers=1, plot=False, progress=None,
                       yes=True)
    assert result.table.num_rows == 2


def test_more_workers_than_cores_warns_and_starts_no_more_workers_than_runs(tmp_path, fmus,
                                                                           monkeypatch):
    from cosim.sweep.execute import LocalPool

    started = []
    init = LocalPool.__init__

    def record(self, fmu, workers=None, plant_map=None, **options):
        started.append(workers)
        init(self, fmu, workers, plant_map, **options)

    monkeypatch.setattr(LocalPool, "__init__", record)
    many = os.cpu_count() + 30
    with pytest.warns(SweepWarning, match=f"--workers {many} is more than the"):
        run_sweep({"run": {"stop_s": 0.05}}, out_dir=tmp_path / "a", workers=many, plot=False,
                  progress=None)
    assert started == [1]  # one run, one worker


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_a_bad_worker_count_is_a_config_error(tmp_path, workers):
    with pytest.raises(ConfigError, match="--workers must be a whole number"):
        run_sweep({}, out_dir=tmp_path / "a", workers=workers, progress=None)


def test_a_malformed_scheduler_address_is_one_line_at_once(tmp_path):
    done = cli(tmp_path, grid(2, 1), "--scheduler", "garbage")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "'garbage' is not a Dask scheduler address" in lines[0]
    assert "tcp://HOST:PORT" in lines[0]


@pytest.mark.parametrize("address", ["tcp://host", "tcp://host:x", "foo://h:1", "tcp://:8786",
                                     "tcp://h:70000", ""])
def test_scheduler_addresses_are_checked_for_their_form(address):
    from cosim.sweep.execute import scheduler_address

    with pytest.raises(ConfigError, match="is not a Dask scheduler address"):
        scheduler_address(address)
    assert scheduler_address("127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert scheduler_address("tls://[::1]:8786") == "tls://[::1]:8786"


def test_more_workers_than_the_memory_holds_are_refused(tmp_path):
    config = {"run": {"stop_s": 0.05},
              "factors": {"plant.Rc": {"distribution": "uniform", "low": 8.0, "high": 12.0}},
              "sampling": {"count": 100_000}}
    with pytest.raises(ConfigError, match=r"--workers 100000 would take about 10 TB"):
        run_sweep(config, out_dir=tmp_path / "a", workers=100_000, progress=None)
    assert not (tmp_path / "a").exists()

"""Robustness sweeps: many co-simulations over varied factors, on local cores or a Dask cluster.

    from cosim.sweep import run_sweep
    result = run_sweep("sweep.toml", out_dir="results/sweep-mass-speed")
    result.table  # pyarrow.Table, one row per run

The parts, in the order data flows: `config` (TOML → SweepConfig), `cases` (grid × samples →
run specs with stable ids), `execute` + `worker` (local process pool or Dask; one FMU instance
per worker, reset between runs), `journal` (finished rows, for --resume), `table` (Parquet and
CSV), `figures`, and `cli` (`maglev-cosim sweep`).
"""

from cosim.sweep.cases import Case, expand
from cosim.sweep.config import Factor, SweepConfig, load_config, parse_config
from cosim.sweep.runner import SweepResult, run_sweep

__all__ = ["Case", "Factor", "SweepConfig", "SweepResult", "expand", "load_config",
           "parse_config", "run_sweep"]

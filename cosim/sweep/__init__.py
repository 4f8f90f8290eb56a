"""Robustness sweeps: many co-simulations over varied factors, on local cores or a Dask cluster.

    from cosim.sweep import run_sweep
    result = run_sweep("sweep.toml", out_dir="results/sweep-mass-speed")
    result.table  # pyarrow.Table, one row per run

The parts, in the order data flows: `config` (TOML → SweepConfig), `cases` (grid × samples →
run specs with ids that name everything a run reads, and the size of a sweep), `execute` +
`worker` (local worker processes or Dask; one FMU instance per worker, reset between runs),
`journal` (finished rows, for --resume), `table` (Parquet and CSV), `figures`, `runner` (how a
sweep starts and stops) and `cli` (`maglev-cosim sweep`).
"""

from cosim.sweep.cases import Case, expand
from cosim.sweep.config import Factor, SweepConfig, load_config, parse_config
from cosim.sweep.journal import SweepWarning
from cosim.sweep.runner import SweepInterrupted, SweepResult, run_sweep

__all__ = ["Case", "Factor", "SweepConfig", "SweepInterrupted", "SweepResult", "SweepWarning",
           "expand", "load_config", "parse_config", "run_sweep"]

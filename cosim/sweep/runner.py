"""`run_sweep(config)`: expand the runs, execute what is missing, journal, table, figures."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import pyarrow as pa

from cosim.errors import ConfigError
from cosim.sweep.cases import Case, expand
from cosim.sweep.config import SweepConfig, load_config, parse_config
from cosim.sweep.execute import DaskPool, LocalPool
from cosim.sweep.journal import Journal
from cosim.sweep.progress import Progress
from cosim.sweep.table import to_table, write_series, write_table


@dataclass
class SweepResult:
    """The table (one row per run, sweep order), what was written, and how many failed."""

    table: pa.Table
    config: SweepConfig
    out_dir: Path
    ran: int
    resumed: int
    files: list[Path] = field(default_factory=list)

    @property
    def failed(self) -> int:
        return sum(s != "completed" for s in self.table.column("status").to_pylist())

    def rows(self) -> list[dict]:
        return self.table.to_pylist()


def _config(config: str | Path | dict | SweepConfig) -> SweepConfig:
    if isinstance(config, SweepConfig):
        return config
    if isinstance(config, dict):
        return parse_config(config)
    return load_config(config)


def _plant_path(config: SweepConfig) -> Path:
    if config.run["plant"] is not None:
        return Path(config.run["plant"])
    if config.run["plant_map"] is not None:
        from cosim.plant.map import load_plant_map

        return load_plant_map(config.run["plant_map"]).fmu
    from fmu import ensure_fmus

    return ensure_fmus().fmi2


def run_sweep(
    config: str | Path | dict | SweepConfig,
    out_dir: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    save_series: bool = False,
    plot: bool = True,
    progress: TextIO | bool | None = True,
) -> SweepResult:
    """Run every case of a sweep; finished rows go to out_dir/journal.jsonl as they arrive.

    config: a TOML path, its dict, or a parsed SweepConfig. workers: local processes (default
    all cores). scheduler: a Dask scheduler address (tcp://host:port) instead of local
    processes. resume: run only the cases missing from the journal. overwrite: discard an
    existing journal. save_series: also write series/<run_id>.parquet. progress: where the
    progress line goes (True: stderr; None or False: nowhere).
    """
    from cosim.output import prepare_dir

    cfg = _config(config)
    if out_dir is None:
        stem = cfg.source.stem if cfg.source else "sweep"
        out_dir = Path("results") / f"sweep-{stem}"
    out = prepare_dir(Path(out_dir))
    cases = expand(cfg)
    journal = Journal(out)
    finished = journal.read()
    if finished and not (resume or overwrite):
        raise ConfigError(
            f"{journal.path} already holds {len(finished)} finished runs: pass --resume to "
            "run only the missing ones, --overwrite to start again, or another --out")
    if overwrite:
        journal.clear()
        finished = {}
    wanted = {c.run_id for c in cases}
    done = {rid: row for rid, row in finished.items() if rid in wanted}
    todo = [c for c in cases if c.run_id not in done]
    if save_series:
        (out / "series").mkdir(exist_ok=True)

    rows = list(done.values())
    stream = sys.stderr if progress is True else progress or None
    bar = Progress(len(cases), done=len(done), stream=stream) if stream else None
    try:
        if todo:
            rows += _execute(cfg, todo, journal, scheduler, workers, save_series, out, bar)
    finally:
        journal.close()
        if bar:
            bar.finish()
        table = to_table(_renumber(rows, cases), cfg.factors)
        files = write_table(table, out)
    if plot:
        files += _figures(table, cfg, out)
    return SweepResult(table=table, config=cfg, out_dir=out, ran=len(todo), resumed=len(done),
                       files=files)


def _renumber(rows: list[dict], cases: list[Case]) -> list[dict]:
    """Journal rows carry their case; the current sweep order decides (a grid may grow)."""
    index = {c.run_id: c.index for c in cases}
    return [row | {"case": index[row["run_id"]]} for row in rows if row["run_id"] in index]


def _refuse_redesign_of_unmodelled(plant_map: Path, fmu: Path, interface: str) -> None:
    """Redesign means the paper's model at the perturbed parameters: wrong for a plant whose
    gains come from its own matrices or linearisation."""
    from cosim.run import mapped_plant

    source = mapped_plant(plant_map, fmu, interface)[2].source
    if not source.startswith("analytic"):
        raise ConfigError(
            f"controller.redesign = true designs from the paper's analytic model, but "
            f"{plant_map.name} gives its own ({source.split(' ')[0]}) model: set linear_model = "
            "\"analytic\" in the map, or sweep without redesign")


def _execute(cfg: SweepConfig, todo: list[Case], journal: Journal, scheduler: str | None,
             workers: int | None, save_series: bool, out: Path,
             bar: Progress | None) -> list[dict]:
    fmu = _plant_path(cfg)
    plant_map = Path(cfg.run["plant_map"]) if cfg.run["plant_map"] else None
    if plant_map is not None and cfg.controller["redesign"]:
        _refuse_redesign_of_unmodelled(plant_map, fmu, cfg.run["interface"])
    pool = DaskPool(scheduler, fmu, plant_map) if scheduler else LocalPool(fmu, workers,
                                                                              plant_map)
    rows = []
    with pool:
        for case, result, series in pool.run(todo, with_series=save_series):
            row = {"case": case.index, "run_id": case.run_id, **case.factors, **result}
            if series is not None:
                write_series(series, out / "series" / f"{case.run_id}.parquet")
            journal.append(row)
            rows.append(row)
            if bar:
                bar.update(row["status"] == "completed")
    return rows


def _figures(table: pa.Table, cfg: SweepConfig, out: Path) -> list[Path]:
    from cosim.sweep.figures import metric_figures, pass_fail_map

    if not cfg.factors or table.num_rows == 0:
        return []
    folder = out / "figures"
    folder.mkdir(exist_ok=True)
    by = cfg.figure_by
    if by is None:  # colour by the first factor with text values (e.g. controller.name)
        by = next((f.address for f in cfg.factors if f.kind is str), None)
    numeric = [f.address for f in cfg.factors if f.address != by] or [cfg.factors[0].address]
    paths = metric_figures(table, numeric, folder, by=by, metrics=cfg.figure_metrics)
    gridded = [f.address for f in cfg.grid if f.address != by]  # a map needs a grid
    pair = cfg.figure_map or (tuple(gridded[:2]) if len(gridded) >= 2 else None)
    if pair:
        paths.append(pass_fail_map(table, *pair, folder, by=by if by not in pair else None))
    return paths

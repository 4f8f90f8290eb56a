"""The same sweep on a real Dask cluster (scheduler + two workers on 127.0.0.1) as locally."""

import os
import socket
import subprocess
import sys
import time

import pytest

from cosim.sweep import run_sweep

DASK = [sys.executable, "-m", "distributed.cli.dask_"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    """`dask scheduler` and two single-thread `dask worker`s, loopback only, always stopped."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = os.environ | {"DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    log = open(tmp_path / "dask.log", "w")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", "127.0.0.1:0", "--no-show"],
                              stdout=log, stderr=subprocess.STDOUT, env=env,
                              cwd=tmp_path)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address,
                 "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                 "--dashboard-address", "127.0.0.1:0", "--name", f"w{i}",
                 "--local-directory", str(tmp_path / f"w{i}"), "--death-timeout", "30"],
                stdout=log, stderr=subprocess.STDOUT, env=env, cwd=tmp_path))
        from distributed import Client

        client = Client(address, timeout="30s", set_as_default=False)
        client.wait_for_workers(2, timeout=60)
        yield address
        client.shutdown()  # scheduler and workers exit cleanly (a SIGTERM makes them linger)
    finally:
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def test_dask_cluster_gives_the_same_table_as_local_processes(small_config, tmp_path, cluster):
    t0 = time.perf_counter()
    local = run_sweep(small_config, out_dir=tmp_path / "local", workers=2, plot=False,
                      progress=None)
    t1 = time.perf_counter()
    remote = run_sweep(small_config, out_dir=tmp_path / "dask", scheduler=cluster, plot=False,
                       progress=None)
    print(f"local {t1 - t0:.2f} s, dask {time.perf_counter() - t1:.2f} s")
    assert time.perf_counter() - t1 < 60  # bounded: 8 runs of 0.3 s take well under a second
    # Same FMU binary, same runs, same order of operations: bit-identical, not merely close.
    assert remote.table.equals(local.table)
    assert remote.table.num_rows == 8
    assert remote.failed == 2  # lqr with 1600 kg hits the rail, on both plant Rc samples


def test_ctrl_c_stops_a_dask_sweep_with_the_table_of_its_finished_rows(tmp_path, cluster,
                                                                       monkeypatch):
    import signal

    import pyarrow.parquet as pq

    from cosim.sweep import SweepInterrupted
    from cosim.sweep.journal import Journal

    append = Journal.append

    def ctrl_c_after_two(self, row):
        append(self, row)
        if len(self.read()) == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(Journal, "append", ctrl_c_after_two)
    config = {"run": {"stop_s": 0.05},
              "factors": {"scenario.mass_kg": [1000.0 + i for i in range(400)]}}
    with pytest.raises(SweepInterrupted) as stopped:
        run_sweep(config, out_dir=tmp_path / "out", scheduler=cluster, plot=False,
                  progress=None)
    table = pq.read_table(tmp_path / "out" / "sweep.parquet")
    assert 2 <= table.num_rows == stopped.value.finished < 400
    assert set(table.column("run_id").to_pylist()) == set(Journal(tmp_path / "out").read())

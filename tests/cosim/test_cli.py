"""The command line: bad options give one clear line and a non-zero exit, never a traceback."""

import subprocess
import sys

import pytest


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize(
    "args,expected",
    [
        (["run", "--controller", "no-such-controller"], "invalid choice: 'no-such-controller'"),
        (["run", "--scenario", "no-such-scenario"], "invalid choice: 'no-such-scenario'"),
        (["run", "--step", "0"], "must be positive"),
        (["run", "--step", "-0.001"], "must be positive"),
        (["run", "--step", "fast"], "is not a number"),
        (["run", "--stop", "1", "--start", "2"], "must be after --start"),
        (["run", "--interface", "se"], "invalid choice: 'se'"),
        (["run", "--record-every", "0"], "must be at least 1"),
        (["run", "--record-every", "2.0"], "'2.0' is not a whole number"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        # accepted once, then a traceback from the middle of the run
        (["run", "--isolate", "--timeout", "inf"], "--timeout must be a finite number, got inf"),
        (["run", "--timeout", "1e9"], "--timeout must be at most 1e+06"),  # poll(2)'s limit
        (["run", "--observer-gain", "inf"], "--observer-gain must be a finite number"),
        (["run", "--controller", "lqri", "--integral-weight", "inf"],
         "--integral-weight must be a finite number"),
        (["run", "--mass-kg", "inf"], "--mass-kg must be a finite number"),
        # finite and positive, but no design exists: one line, no numpy warning before it
        (["run", "--observer-gain", "1e300", "--stop", "0.1"], "non-finite gains"),
        (["run", "--controller", "lqri", "--integral-weight", "1e-300", "--stop", "0.1"],
         "cannot design the lqri controller with integral_weight = 1e-300"),
    ],
)
def test_bad_option_is_one_line_and_exit_2(args, expected):
    p = cli(*args)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert expected in p.stderr


def test_unwritable_output_folder_is_reported_before_simulating(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    p = cli("run", "--out", str(blocker / "run"), "--no-plot")
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert "cannot write to output folder" in p.stderr and str(blocker) in p.stderr


def test_missing_plant_fmu_is_named(tmp_path):
    p = cli("run", "--plant", str(tmp_path / "nope.fmu"), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "nope.fmu does not exist" in p.stderr and "Traceback" not in p.stderr


def test_corrupt_plant_fmu_is_named(tmp_path):
    bad = tmp_path / "broken.fmu"
    bad.write_bytes(b"this is not a zip archive")
    p = cli("run", "--plant", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "broken.fmu is not a readable FMU" in p.stderr and "Traceback" not in p.stderr


def test_run_prints_the_table_ii_verdict(fmus, tmp_path):
    p = cli("run", "--plant", str(fmus.fmi2), "--stop", "3", "--no-plot",
            "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    assert "Table II: peak_gap_dev_m pass" in p.stdout
    assert (tmp_path / "r" / "result.csv").is_file()


def test_record_every_thins_the_file_and_never_a_metric(fmus, tmp_path):
    import json

    summaries = {}
    for every in ("1", "100000"):  # 100 000: only the row at t = 0 is written
        out = tmp_path / every
        p = cli("run", "--plant", str(fmus.fmi2), "--no-plot", "--record-every", every,
                "--out", str(out))
        assert p.returncode == 0, p.stderr
        assert "peak gap deviation 5.737 mm" in p.stdout, p.stdout  # Fig. 2: 5.74 mm, not 0
        summaries[every] = json.loads((out / "summary.json").read_text())
        assert summaries[every]["options"]["record_every"] == int(every)
    rows = (tmp_path / "100000" / "result.csv").read_text().splitlines()
    assert len(rows) == 2  # the header and t = 0
    full, thin = summaries["1"], summaries["100000"]
    assert {k: v for k, v in full.items() if k != "options"} == {
        k: v for k, v in thin.items() if k != "options"}


def test_version_is_the_distributions():
    from importlib.metadata import version

    done = cli("--version")
    assert done.returncode == 0 and done.stdout == f"maglev-cosim {version('maglev-cosim')}\n"


@pytest.mark.parametrize("command", ["run", "reproduce", "check-plant", "build-fmu"])
def test_every_option_that_takes_a_value_says_its_default(command):
    import argparse

    from cosim.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    silent = [a.option_strings[0] for a in sub.choices[command]._actions
              if a.option_strings and a.nargs != 0 and "default" not in (a.help or "")]
    assert silent == []

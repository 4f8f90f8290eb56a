"""`maglev-cosim regress` end to end, through its own add_parser and command."""

import argparse

import pytest

from cosim.errors import ConfigError
from cosim.regress.cli import add_parser, command

CASE = "lqr-load-cs-fmi2"  # a CS case: 0.1 s per run


def regress(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="maglev-cosim")
    add_parser(parser.add_subparsers(dest="command"))
    return command(parser.parse_args(["regress", *argv]))


def test_update_then_check_then_catch_a_drift(tmp_path, capsys):
    refs, report = tmp_path / "refs", tmp_path / "out" / "report.md"
    assert regress("--reference", str(refs), "--case", CASE, "--update") == 0
    assert f"{CASE}: new (251 rows)" in capsys.readouterr().out
    assert regress("--reference", str(refs), "--case", CASE, "--update") == 0
    assert f"{CASE}: unchanged" in capsys.readouterr().out  # reruns are bit for bit

    assert regress("--reference", str(refs), "--case", CASE) == 0
    out = capsys.readouterr().out
    assert "1 of 1 cases pass" in out and "FAIL" not in out

    csv = refs / CASE / f"{CASE}_ref.csv"
    lines = csv.read_text().splitlines()
    cells = lines[101].split(",")  # t = 2.0 s
    cells[3] = repr(float(cells[3]) + 1e-4)  # velocity off by 100 tolerances
    lines[101] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    assert regress("--reference", str(refs), "--case", CASE, "--report", str(report)) == 1
    out = capsys.readouterr().out
    assert "FAIL from t = 2 s" in out and "0 of 1 cases pass" in out
    md = report.read_text()
    assert f"| {CASE} | velocity | 0.0001 | 1e-06 | 2 | FAIL from t = 2 s |" in md
    png = report.parent / "report_plots" / f"{CASE}_velocity.png"
    assert png.stat().st_size > 10_000  # a real figure, not an empty file
    assert f"![{CASE} velocity](report_plots/{CASE}_velocity.png)" in md

    assert regress("--reference", str(refs), "--case", CASE, "--update") == 0
    # what changed: the hand edit, found again as the old reference's velocity
    assert f"{CASE}: changed (velocity: fails first at t = 2 s" in capsys.readouterr().out


def test_loose_mode_passes_the_same_drift(tmp_path, capsys):
    refs = tmp_path / "refs"
    regress("--reference", str(refs), "--case", CASE, "--update")
    csv = refs / CASE / f"{CASE}_ref.csv"
    lines = csv.read_text().splitlines()
    cells = lines[101].split(",")
    cells[3] = repr(float(cells[3]) + 1e-4)
    lines[101] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    assert regress("--reference", str(refs), "--case", CASE, "--loose") == 0


def test_unknown_case_and_missing_folder_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown regression case 'dobc'; the cases are: dobc-"):
        regress("--case", "dobc")
    with pytest.raises(ConfigError, match="reference folder .*nowhere does not exist"):
        regress("--reference", str(tmp_path / "nowhere"), "--case", CASE)
    with pytest.raises(ConfigError, match="takes no --report"):
        regress("--update", "--report", str(tmp_path / "r.md"), "--case", CASE)


def test_an_unwritable_report_is_one_line_before_any_case_runs(tmp_path):
    import subprocess
    import sys

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    p = subprocess.run([sys.executable, "-m", "cosim", "regress", "--report",
                        str(blocker / "r.md")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "cannot write" in p.stderr
    assert p.stdout == ""  # refused up front: no case ran, no table was printed


def test_without_the_projects_suite_the_message_says_what_to_pass(tmp_path, monkeypatch):
    # an installed wheel has no tests/reference/suite.toml (the wheel smoke test of .ci/run
    # checks the same through the installed command)
    from cosim.regress import runner

    monkeypatch.setattr(runner, "DEFAULT_SUITE", tmp_path / "tests" / "reference" / "suite.toml")
    with pytest.raises(ConfigError, match=r"not of an installed package: pass --suite FILE \(a "
                                          r"suite of your own\) or --crosscheck DIR"):
        regress("--case", CASE)

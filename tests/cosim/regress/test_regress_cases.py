"""Every case of the project's suite against its committed reference; the references stay
small; a case made in code works too."""

import pytest

from cosim.regress.cases import ClosedLoopCase, FmuCase, own_fmu, own_map
from cosim.regress.runner import check_case, own_suite, update_case

CASES = own_suite().cases


@pytest.mark.parametrize("name", list(CASES))
def test_case_matches_its_committed_reference(checks, name):
    check = checks[name]
    assert check.passed, check.summary()
    # Same interface, same FMU: measured bit for bit identical run to run, so well inside the
    # tolerances (which also cover a CS/ME solver change); half of them leaves room for a
    # compiler's last digits on another machine.
    worst = max(check.comparison.signals, key=lambda s: s.ratio)
    assert worst.ratio < 0.5, worst.describe()


def test_references_are_small(reference_dir):
    csvs = list(reference_dir.glob("*/*.csv"))
    assert len(csvs) >= len(CASES)
    # The budget: a few hundred kB per CSV, well under 10 MB in all.
    assert max(p.stat().st_size for p in csvs) < 200_000
    assert sum(p.stat().st_size for p in reference_dir.rglob("*")) < 3_000_000


def test_every_case_folder_has_the_cross_check_files(reference_dir):
    for name, case in CASES.items():
        folder = reference_dir / name
        files = {p.name for p in folder.iterdir()}
        expected = {f"{name}_ref.csv", f"{name}_ref.opt", "ReadMe.md"}
        if isinstance(case, FmuCase) and case.inputs is not None:
            expected.add(f"{name}_in.csv")
        assert files == expected, name


def test_the_suite_holds_the_project_s_28_cases():
    assert len(CASES) == 28
    assert sum(isinstance(c, FmuCase) for c in CASES.values()) == 4


def test_a_case_made_in_code_with_its_own_plant_and_map_runs(tmp_path):
    case = ClosedLoopCase("extra-dobc-track", "dobc", "track", plant=own_fmu(3),
                          plant_map=own_map, stop_s=1.0)
    assert update_case(case, tmp_path).status == "new"
    check = check_case(case, tmp_path)
    assert check.passed, check.summary()
    # Rerun of the same CS case: bit for bit (measured), so exactly zero error.
    assert max(s.worst_error for s in check.comparison.signals) == 0.0

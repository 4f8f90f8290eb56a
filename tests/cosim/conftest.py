"""Fixtures of the tests of a run's figure helper (test_figure_process.py,
test_helpers_hostile.py): a short run, and its figures as drawn in the test's own process."""

import pytest


@pytest.fixture(scope="module")
def result():
    from cosim import run

    return run(stop_s=0.3)


@pytest.fixture(scope="module")
def drawn_here(result, tmp_path_factory) -> dict[str, bytes]:
    from cosim.plots import RUN_FIGURE_NAMES, run_figure, save_run_figure

    folder = tmp_path_factory.mktemp("here")
    for name in RUN_FIGURE_NAMES:
        save_run_figure(run_figure(result, name), folder / name)
    return {name: (folder / name).read_bytes() for name in RUN_FIGURE_NAMES}

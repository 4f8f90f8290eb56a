"""The sweep's progress line: its time left is measured from the runs, not from start-up."""

import io
import re

from cosim.sweep.progress import Progress


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _left(line: str) -> float | None:
    match = re.search(r"(\d+) s left", line)
    return float(match[1]) if match else None


def test_start_up_does_not_enter_the_estimate():
    # 2 workers, 5 s to start them (spawn, imports, FMU load), then runs of 0.1 s each, the
    # first on each worker 1 s longer (it opens the FMU): 100 runs take 5 s more
    clock, out = Clock(), io.StringIO()
    p = Progress(100, stream=out, every_s=0.0, workers=2, clock=clock)
    clock.now = 5.0
    estimates = []
    for i in range(100):
        clock.now += 0.05
        p.update(True, 1.1 if i < 2 else 0.1)
        estimates.append(_left(p.line()))
    assert estimates[:4] == [None] * 4  # not before more than 2 × workers runs finished
    # after the 5th run, 95 runs are left: 48 rounds of 0.1 s on 2 workers
    assert estimates[4] == round(48 * 0.1)
    assert all(e is not None and e <= 5 for e in estimates[4:-1])
    assert "time left not known yet" in out.getvalue().splitlines()[0]
    assert p.line() == "sweep: 100/100 runs, 0 failed, all done"


def test_rate_counts_workers_and_failures():
    p = Progress(10, stream=io.StringIO(), workers=4, clock=Clock())
    for i in range(9):
        p.update(i != 3, 0.5)
    # 9 runs of 0.5 s on 4 workers: 8 runs/s, 1 run left takes one round
    assert p.line() == "sweep: 9/10 runs, 1 failed, 8.0 runs/s, 0 s left"
    assert p.seconds_left() == 0.5


def test_resumed_runs_are_done_but_not_timed():
    p = Progress(20, done=15, stream=io.StringIO(), workers=1, clock=Clock())
    p.update(True, 2.0)
    p.update(True, 2.0)
    assert p.seconds_left() is None
    p.update(True, 2.0)
    assert p.done == 18 and p.seconds_left() == 4.0


def test_not_a_terminal_writes_a_line_every_interval():
    clock, out = Clock(), io.StringIO()
    p = Progress(50, stream=out, every_s=5.0, workers=1, clock=clock)
    for _ in range(50):
        clock.now += 1.0
        p.update(True, 1.0)
    p.finish()
    lines = out.getvalue().splitlines()
    # at 1 s, then every 6 s (more than 5 s after the last), then the final line
    assert len(lines) == 10 and lines[-1].startswith("sweep: 50/50 runs")

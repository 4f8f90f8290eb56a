"""run_sweep from a plain script without an `if __name__ == "__main__":` guard, as most users
write a first script: the workers start as `python -m cosim.sweep.worker`, so they never run
the user's main module again (multiprocessing's spawn would re-import it, and the script
would start a second sweep inside each worker)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

SCRIPT = """\
import cosim.sweep

print("script started", flush=True)
result = cosim.sweep.run_sweep(
    {"run": {"stop_s": 0.05}, "factors": {"scenario.mass_kg": [1000.0, 1100.0, 1200.0]}},
    out_dir="out", workers=2, progress=None, plot=False)
print("rows", result.table.num_rows, "failed", result.failed)
"""


def test_a_guardless_script_runs_a_sweep_on_two_workers(tmp_path, fmus):
    script = tmp_path / "first_sweep.py"
    script.write_text(SCRIPT)
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    # the script ran once, in this process alone, and the sweep in full
    assert done.stdout.splitlines() == ["script started", "rows 3 failed 0"]

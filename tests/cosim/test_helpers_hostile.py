"""The helper processes of `maglev-cosim run` (cosim.figure_process, cosim.csv_process) and the
command's start-up (cosim.__main__) under a hostile user: Ctrl-C at awkward moments, helpers
killed outright. Each case ends with one line (no traceback), in time, and with no process of
the run's left behind."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Ctrl-C (to the process alone, as a terminal would to its group) at the first import of
# `module`, through the console entry cosim.__main__:main
_CTRL_C_AT_IMPORT = textwrap.dedent("""
    import os, signal, sys

    class CtrlC:
        def find_spec(self, name, path=None, target=None):
            if name == sys.argv[1]:
                sys.meta_path.remove(self)
                os.kill(os.getpid(), signal.SIGINT)
            return None

    sys.meta_path.insert(0, CtrlC())
    from cosim.__main__ import main
    sys.exit(main(sys.argv[2:]))
""")


def _session(pid: int) -> list[int]:
    """The processes (zombies too) of the session `pid` leads."""
    found = []
    for name in os.listdir("/proc"):
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except (OSError, ValueError):
            continue
        if name.isdigit() and int(stat[stat.rfind(")") + 2:].split()[3]) == pid:
            found.append(int(name))
    return found


@pytest.mark.parametrize("module", ["numpy", "fmpy", "cosim.scenarios"])
def test_ctrl_c_while_the_command_is_imported_is_one_line(module, tmp_path, fmus):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", _CTRL_C_AT_IMPORT, module, "run", "--stop",
                          "0.2", "--out", str(out)],
                         env=dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path)),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    stdout, stderr = p.communicate(timeout=60)
    assert (p.returncode, stdout, stderr) == (130, "", "maglev-cosim: interrupted\n")
    assert _session(p.pid) == []  # the figure helper, forked before the imports, is gone
    assert not out.exists()  # nothing was simulated

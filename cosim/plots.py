"""Figures of a run and of the paper reproduction (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# column, y label, scale to the plotted unit, file name
RUN_FIGURES = (
    ("gap_dev", "air gap deviation z_t − z [mm]", 1e3, "gap.png"),
    ("u_coil", "coil voltage deviation u_coil [V]", 1.0, "voltage.png"),
    ("current", "coil current I [A]", 1.0, "current.png"),
    ("velocity", "magnet vertical velocity ż [m/s]", 1.0, "velocity.png"),
)


def save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(result, out_dir: Path) -> list[Path]:
    traj = result.trajectory
    cfg = result.config
    title = f"{cfg['controller']} on scenario {cfg['scenario']['name']} ({cfg['interface']})"
    paths = []
    for column, label, scale, name in RUN_FIGURES:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(traj["time"], traj[column] * scale)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        paths.append(save(fig, out_dir / name))
    return paths

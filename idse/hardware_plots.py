"""The IDSE-mode figure: each active joint on hardware beside the simulation, and their currents."""

from pathlib import Path

from models.runlog import RunLog
from models.units import DEG_PER_RAD


def write_hardware_vs_sim(log: RunLog, path: Path) -> Path:
    """One row per active joint: angle (hardware, simulation, reference) and current (hardware, simulation)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from idse.report.plots import save_png

    joints = log.joint_names
    fig, axes = plt.subplots(len(joints), 2, figsize=(10.0, 2.8 * len(joints)), squeeze=False)
    for k, j in enumerate(joints):
        ax, cur = axes[k]
        ax.plot(log.t, log[f"q_{j}"] * DEG_PER_RAD, label="hardware")
        ax.plot(log.t, log[f"sim_q_{j}"] * DEG_PER_RAD, label="simulation")
        ax.plot(log.t, log[f"q_ref_{j}"] * DEG_PER_RAD, "--", label="reference")
        ax.set_ylabel(f"{j} (deg)")
        ax.grid(True)
        cur.plot(log.t, log[f"current_{j}"], label="hardware")
        cur.plot(log.t, log[f"sim_current_{j}"], label="simulation")
        cur.set_ylabel(f"{j} current (A)")
        cur.grid(True)
        if k == 0:
            ax.set_title("Joint angle: hardware and simulation from one controller")
            cur.set_title("Motor current")
            ax.legend()
            cur.legend()
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.tight_layout()
    try:
        return save_png(fig, Path(path))
    finally:
        plt.close(fig)

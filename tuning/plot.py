"""Step-response figure of a tuning: linear model against the nonlinear Drake simulation, angle and current."""

import io
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from models.fileio import atomic_write_bytes


def step_response_figure(result):
    """A matplotlib Figure (Agg canvas, no pyplot state): one column per joint, angle on top, current below."""
    n = len(result.joints)
    fig = Figure(figsize=(5.0 * n, 6.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, n, squeeze=False, sharex="col")
    step = result.spec.step_rad
    for c, jt in enumerate(result.joints):
        ax_q, ax_i = axes[0, c], axes[1, c]
        for label, style in (("linear", "-"), ("nonlinear", "--"), ("firmware", ":")):
            if label in jt.traces:
                t, q, i, _ = jt.traces[label]
                ax_q.plot(t, q / step, style, label=label)
                ax_i.plot(t, i, style, label=label)
        limit = result.spec.current_fraction * jt.model.stall_current
        ax_i.axhline(limit, color="k", lw=0.8, ls=":", label="current limit")
        ax_q.axhline(1.0 + result.spec.criteria.overshoot_percent / 100.0, color="r", lw=0.8, ls=":")
        ax_q.axvline(result.spec.criteria.settling_time_s, color="g", lw=0.8, ls=":")
        ax_q.set_title(f"{jt.joint}: Kp={jt.pid.Kp:.1f} Ki={jt.pid.Ki:.2f} Kd={jt.pid.Kd:.2f}")
        ax_q.set_ylabel(f"q / step ({step} rad)")
        ax_i.set_ylabel("motor current (A)")
        ax_i.set_xlabel("time (s)")
        ax_q.grid(True)
        ax_i.grid(True)
        ax_q.legend(loc="lower right")
    fig.tight_layout()
    return fig


def step_response_png(result, dpi: int = 100) -> bytes:
    """The step-response figure as PNG bytes (for files and for notebooks' ``IPython.display.Image``)."""
    buf = io.BytesIO()
    step_response_figure(result).savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def save_step_response(result, path: Path) -> None:
    """Write the step-response PNG atomically."""
    atomic_write_bytes(Path(path), step_response_png(result))

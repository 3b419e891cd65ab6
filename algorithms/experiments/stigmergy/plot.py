"""The requested speed of every ferry over one run, like the paper's Figures 1 and 2.

matplotlib is optional (the ``plot`` and ``test`` extras); it is imported only here, only when
a plot is asked for, and drawn with the Agg backend (no display needed).
"""

from __future__ import annotations


class PlotUnavailable(RuntimeError):
    pass


def require_matplotlib():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotUnavailable(f"--plot needs matplotlib, which is not installed ({exc}); "
                              "install the 'plot' extra: pip install 'hail-sdk[plot]'") from None
    return Figure, FigureCanvasAgg


def speed_series(result, vehicle_ids) -> dict[str, list[tuple[float, float]]]:
    """Per ferry, the requested speeds ``[(t, speed), ...]`` the algorithm recorded during the run."""
    return {vid: result.recorder.series("requested_speed_m_s", vid) for vid in vehicle_ids}


def plot_speeds(path, series: dict[str, list[tuple[float, float]]], end_time: float, units: dict,
                title: str, predicted_speed: float | None = None) -> None:
    """Write a PNG: requested speed (held until the next change) against time, one trace per ferry."""
    Figure, FigureCanvasAgg = require_matplotlib()
    fig = Figure(figsize=(8, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for vid, points in series.items():
        if not points:
            continue
        ts = [t for t, _ in points] + [max(end_time, points[-1][0])]
        vs = [v for _, v in points] + [points[-1][1]]
        ax.plot(ts, vs, drawstyle="steps-post", label=vid)
    if predicted_speed is not None:
        ax.axhline(predicted_speed, color="grey", linestyle="--", linewidth=1, label="s* (eq. 3)")
    ax.set_xlabel(f"time ({units['time']})")
    ax.set_ylabel(f"requested speed ({units['speed']})")
    ax.set_title(title)
    ax.set_xlim(0, end_time)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, format="png")

"""The four tracks of one run seen from above, the meeting points marked (matplotlib, Agg backend)."""

from __future__ import annotations

import os

from hail_algorithms.experiments.stigmergy.plot import require_matplotlib

from .scenarios import scenario_config


def tracks_of(kwargs: dict) -> tuple[list, list, list]:
    """Run one configuration in this process; (per-vehicle xy track, meeting points xy, vertices xy)."""
    import hail

    cfg = dict(kwargs)
    secret = cfg.pop("secret")
    config = scenario_config(**cfg)
    env = config["algorithm"]["params"]["secret_env"]
    before = os.environ.get(env)
    os.environ[env] = secret
    try:
        run = hail.build_run(hail.parse_config(config))
        hail.run(run, stop_on_signals=False)
    finally:
        if before is None:
            os.environ.pop(env, None)
        else:
            os.environ[env] = before
    algo = run.algorithm
    samples = algo.watch.tracks
    n = len(algo.vertices)
    tracks = [[(pos[i][0], pos[i][1]) for _, pos in samples] for i in range(n)]
    points = [(r["meeting_point"][0], r["meeting_point"][1]) for r in algo.rows()]
    return tracks, points, [(v[0], v[1]) for v in algo.vertices]


def plot_tracks(path, panels) -> None:
    """One panel per rectangle: ``(tracks, meeting points, vertices, size)``."""
    Figure, FigureCanvasAgg = require_matplotlib()
    cols = min(2, len(panels))
    rows = (len(panels) + cols - 1) // cols
    fig = Figure(figsize=(6.5 * cols, 4.5 * rows), dpi=100)
    FigureCanvasAgg(fig)
    for k, (tracks, points, vertices, size) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1)
        xs = [v[0] for v in vertices] + [vertices[0][0]]
        ys = [v[1] for v in vertices] + [vertices[0][1]]
        ax.plot(xs, ys, color="grey", linestyle=":", linewidth=1)
        for i, track in enumerate(tracks):
            ax.plot([p[0] for p in track], [p[1] for p in track], linewidth=1, label=f"uav{i + 1}")
        ax.scatter([p[0] for p in points], [p[1] for p in points], marker="x", color="black", zorder=5,
                   label="meeting points")
        ax.scatter(xs[:-1], ys[:-1], marker="s", color="grey", zorder=4, label="vertices")
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(f"{size[0]:.2f} x {size[1]:.2f} m")
        ax.grid(True, alpha=0.3)
        if k == 0:
            ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png")

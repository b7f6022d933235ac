"""Figures (matplotlib, NumPy arrays in, files out; no pyplot global state).

The run figures follow the paper's Figs. 2-5: robot poses (initial blue, final purple,
intermediate grey; rigid links thick, soft links thinner), the reference in red, the tip path in
green, obstacles with their safe distance r (filled) and avoidance distance R (dashed), and the
tracking-error norm over time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle as _CirclePatch


def _margins(fig: Figure, left=0.75, right=0.15, bottom=0.5, top=0.3, wspace=0.3, hspace=0.3) -> None:
    """Fixed margins in inches (room for tick labels, axis labels and a title) for the figures
    of every run and of ``reproduce``: ``tight_layout`` would draw each figure once more to
    measure its text."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        wspace=wspace, hspace=hspace)


def draw_poses(ax, shapes: np.ndarray, kinds: Sequence[str], x: np.ndarray, xd: np.ndarray, obstacles=None, title=""):
    """Draw a run in the task plane.

    Args:
        shapes: ``(k, n_links, m, 2)`` robot shapes at k instants (first = initial, last = final).
        kinds: link kinds ("rigid"/"soft").
        x, xd: ``(T, 2)`` tip path and reference.
        obstacles: optional ``(centers (m, 2), r (m,), R (m,))``.
    """
    k = shapes.shape[0]
    for j in range(k):
        color = "tab:blue" if j == 0 else ("purple" if j == k - 1 else "0.7")
        z = 3 if j in (0, k - 1) else 1
        for i, kind in enumerate(kinds):
            lw = 3.0 if kind == "rigid" else 1.8
            ax.plot(shapes[j, i, :, 0], shapes[j, i, :, 1], color=color, lw=lw, zorder=z, solid_capstyle="round")
    ax.plot(xd[:, 0], xd[:, 1], color="red", lw=1.5, label="reference", zorder=4)
    ax.plot(x[:, 0], x[:, 1], color="green", lw=1.2, label="tip", zorder=5)
    if obstacles is not None:
        for c, r, R in zip(*obstacles):
            ax.add_patch(_CirclePatch(c, r, color="k", alpha=0.6, zorder=2))
            ax.add_patch(_CirclePatch(c, R, fill=False, ls="--", color="k", zorder=2))
    ax.plot([0], [0], "ks", ms=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def draw_error_norms(ax, t: np.ndarray, errors: Mapping[str, np.ndarray], title=""):
    """‖e(t)‖ of several runs."""
    for name, en in errors.items():
        ax.plot(t, en, label=name, lw=1.2)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖e‖ [m]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)


def save_run_figures(out: Path, run: Mapping[str, np.ndarray], kinds, obstacles=None, name="run") -> list[Path]:
    """``pose.png`` and ``error.png`` of one run (``run`` holds t, x, xd, e, shapes); the poses
    of a spatial run (3D shapes) in 3D (:func:`draw_poses_3d`)."""
    out = Path(out)
    if run["shapes"].shape[-1] == 3:
        fig = Figure(figsize=(5.5, 5.5))
        draw_poses_3d(fig.add_subplot(projection="3d"), run["shapes"], kinds, run["x"], name, run["xd"], obstacles)
    else:
        fig = Figure(figsize=(5, 5))
        draw_poses(fig.add_subplot(), run["shapes"], kinds, run["x"], run["xd"], obstacles, name)
        _margins(fig)
    p1 = out / "pose.png"
    fig.savefig(p1, dpi=110)
    fig = Figure(figsize=(6, 3))
    draw_error_norms(fig.add_subplot(), run["t"], {name: np.linalg.norm(run["e"], axis=1)})
    _margins(fig)
    p2 = out / "error.png"
    fig.savefig(p2, dpi=110)
    return [p1, p2]


def save_pose_grid(path: Path, runs: Mapping[str, Mapping[str, np.ndarray]], kinds, obstacles=None, ncols=2):
    """Several runs' poses side by side (the paper's Figs. 2 and 4)."""
    n = len(runs)
    nrows = (n + ncols - 1) // ncols
    fig = Figure(figsize=(4.2 * ncols, 4.2 * nrows))
    for k, (name, run) in enumerate(runs.items()):
        draw_poses(fig.add_subplot(nrows, ncols, k + 1), run["shapes"], kinds, run["x"], run["xd"], obstacles, name)
    _margins(fig)
    fig.savefig(path, dpi=110)
    return path


def save_error_figure(path: Path, runs: Mapping[str, Mapping[str, np.ndarray]], title=""):
    """Error norms of several runs in one plot (the paper's Figs. 3 and 5)."""
    fig = Figure(figsize=(7, 3.4))
    draw_error_norms(fig.add_subplot(), next(iter(runs.values()))["t"],
                     {k: np.linalg.norm(v["e"], axis=1) for k, v in runs.items()}, title)
    _margins(fig)
    fig.savefig(path, dpi=110)
    return path


def save_coordinate_figure(path: Path, runs: Mapping[str, Mapping[str, np.ndarray]], index: Sequence[int],
                           labels: Sequence[str], low=None, high=None, title=""):
    """Chosen coordinates q_i(t) of several runs, one panel per coordinate, with the limits
    ``low[k]``, ``high[k]`` of panel k drawn dashed (None or ±inf: no line)."""
    fig = Figure(figsize=(7, 2.4 * len(index)))
    for k, (i, label) in enumerate(zip(index, labels, strict=True)):
        ax = fig.add_subplot(len(index), 1, k + 1)
        for name, run in runs.items():
            ax.plot(run["t"], run["q"][:, i], lw=1.0, label=name)
        for lim in (low, high):
            if lim is not None and np.isfinite(lim[k]):
                ax.axhline(lim[k], color="k", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.set_title(title, fontsize=9)
            ax.legend(fontsize=7)
    ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def save_ecdf(path: Path, series: Mapping[str, np.ndarray], xlabel: str, log: bool = True) -> None:
    """Empirical CDFs of one or more samples (``log``: a log x axis), one line per ``series`` entry."""
    fig = Figure(figsize=(6, 3.6))
    ax = fig.add_subplot()
    for label, x in series.items():
        x = np.sort(np.asarray(x, dtype=float))
        ax.step(x, np.arange(1, x.size + 1) / max(x.size, 1), where="post", label=label)
    if log:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of samples")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def draw_poses_3d(ax, shapes: np.ndarray, kinds: Sequence[str], x: np.ndarray | None = None, title="",
                  xd: np.ndarray | None = None, obstacles=None):
    """Draw a spatial robot's poses on a 3D axes (``projection="3d"``), in the style of
    :func:`draw_poses`.

    Args:
        shapes: ``(k, n_links, m, 3)`` robot shapes at k instants (first = initial, last = final).
        kinds: link kinds ("rigid"/"soft").
        x: optional ``(T, 3)`` tip path; xd: optional ``(T, 3)`` reference.
        obstacles: optional ``(centers (m, 3), r (m,), R (m,))``: spheres of radius r (solid)
            and R (wire).
    """
    k = shapes.shape[0]
    for j in range(k):
        color = "tab:blue" if j == 0 else ("purple" if j == k - 1 else "0.7")
        for i, kind in enumerate(kinds):
            lw = 3.0 if kind == "rigid" else 1.8
            ax.plot(shapes[j, i, :, 0], shapes[j, i, :, 1], shapes[j, i, :, 2], color=color, lw=lw)
    if xd is not None:
        ax.plot(xd[:, 0], xd[:, 1], xd[:, 2], color="red", lw=1.2, label="reference")
    if x is not None:
        ax.plot(x[:, 0], x[:, 1], x[:, 2], color="green", lw=1.2, label="tip")
    if obstacles is not None:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
        for c, r, R in zip(*obstacles):
            ax.plot_surface(*(c[:, None, None] + r * sphere), color="k", alpha=0.5, linewidth=0)
            ax.plot_wireframe(*(c[:, None, None] + R * sphere), color="k", lw=0.3, alpha=0.3)
    ax.plot([0], [0], [0], "ks", ms=6)
    pts = [shapes.reshape(-1, 3)] + ([] if xd is None else [xd[np.all(np.isfinite(xd), axis=1)]])
    if obstacles is not None:  # each sphere's six extreme points
        for c, r in zip(obstacles[0], obstacles[1]):
            pts.append(np.asarray(c)[None] + float(r) * np.concatenate([np.eye(3), -np.eye(3)]))
    pts = np.concatenate(pts)
    half = 0.5 * float(np.max(np.ptp(pts, axis=0))) + 1e-9
    mid = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    if title:
        ax.set_title(title, fontsize=9)


def save_spatial_pose_grid(path: Path, runs: Mapping[str, Mapping[str, np.ndarray]], kinds, obstacles=None, ncols=2):
    """Several spatial runs' poses side by side in 3D (:func:`draw_poses_3d`; each run holds
    shapes, x and xd)."""
    n = len(runs)
    nrows = (n + ncols - 1) // ncols
    fig = Figure(figsize=(4.6 * ncols, 4.6 * nrows))
    for k, (name, run) in enumerate(runs.items()):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        draw_poses_3d(ax, run["shapes"], kinds, run["x"], name, run["xd"], obstacles)
    fig.savefig(path, dpi=100)


def save_spatial_poses(path: Path, shapes: np.ndarray, kinds: Sequence[str], x: np.ndarray | None = None,
                       title="") -> Path:
    """Write :func:`draw_poses_3d` of one motion to ``path`` (PNG)."""
    fig = Figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    draw_poses_3d(ax, shapes, kinds, x, title)
    fig.savefig(path, dpi=110)
    return Path(path)

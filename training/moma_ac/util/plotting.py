"""Pareto-front plots (matplotlib, headless)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib.pyplot on the headless Agg backend (the one place that selects it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, path: str | Path) -> Path:
    """Write the figure at `path` atomically (a temp file in its directory, renamed over it: a kill leaves the
    previous file, and a hardlink's other name keeps its bytes); the format is the suffix's (png without one)."""
    import io

    import matplotlib

    from moma_ac.util.io import atomic_write_bytes
    path = Path(path)
    try:
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format=path.suffix[1:].lower() or matplotlib.rcParams["savefig.format"])
        atomic_write_bytes(path, buf.getvalue())
    finally:
        pyplot().close(fig)
    return path


def axis_label(objective: str) -> str:
    """An objective's return as an axis reads it: the name, and what the number is (a sum over an episode of
    the per-step reward, 1000 steps in the paper's protocol; MO-Gymnasium's rewards are velocities in m/s,
    heights in m and negated squared controls, so a return is in those units times steps)."""
    return f"{objective} return (sum over an episode)"


def draw_hv_reference(ax, hv_ref: float | None) -> None:
    """The hypervolume's reference point and the box it bounds (points outside it add no HV)."""
    if hv_ref is None:
        return
    ax.scatter([hv_ref], [hv_ref], marker="x", s=60, c="black", zorder=6, label=f"HV reference ({hv_ref:g}, {hv_ref:g})")
    ax.axvline(hv_ref, c="black", lw=0.6, ls=":")
    ax.axhline(hv_ref, c="black", lw=0.6, ls=":")


def plot_front(returns: np.ndarray, front: np.ndarray, objectives, path: str | Path, title: str = "",
               live: np.ndarray | None = None, live_labels: list[str] | None = None,
               hv_ref: float | None = None) -> Path:
    """Scatter of every omega's mean return, the undominated front highlighted; optional live episodes and
    the HV reference point (where the figure stands beside an HV figure)."""
    return save(front_figure(returns, front, objectives, title, live, live_labels, hv_ref), path)


def front_figure(returns: np.ndarray, front: np.ndarray, objectives, title: str = "",
                 live: np.ndarray | None = None, live_labels: list[str] | None = None,
                 hv_ref: float | None = None):
    """The figure `plot_front` saves (TensorBoard and W&B log it as it is)."""
    plt = pyplot()
    returns, front = np.asarray(returns), np.asarray(front)
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    ax.scatter(returns[:, 0], returns[:, 1], s=12, c="0.7", label="mean return per omega")
    order = np.argsort(front[:, 0])
    ax.plot(front[order, 0], front[order, 1], "o-", c="tab:blue", ms=4, label=f"Pareto front ({len(front)})")
    if live is not None and len(live):
        live = np.asarray(live)
        ax.scatter(live[:, 0], live[:, 1], marker="*", s=120, c="tab:red", zorder=5, label="live episodes")
        for k, (x, y) in enumerate(live[:, :2]):
            if live_labels:
                ax.annotate(live_labels[k], (x, y), textcoords="offset points", xytext=(5, 5), fontsize=7)
    draw_hv_reference(ax, hv_ref)
    ax.set_xlabel(axis_label(objectives[0]))
    ax.set_ylabel(axis_label(objectives[1]))
    ax.set_title(title + ("" if len(objectives) == 2 else f" (first 2 of {len(objectives)} objectives)"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_per_omega(weights: np.ndarray, returns: np.ndarray, objectives, path: str | Path, title: str = "",
                   before: np.ndarray | None = None, before_label: str = "before") -> Path:
    """What each omega gives: the conditioned policy's mean return of every objective against omega_0,
    and its utility omega . V beside it (the terms the paper's EUM averages). `before` [same shape as returns]:
    another policy's returns at the same omegas, drawn dashed (e.g. a distilled bundle's teacher)."""
    plt = pyplot()
    weights, returns = np.asarray(weights), np.asarray(returns)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for j, name in enumerate(objectives):
        line, = axes[0].plot(weights[:, 0], returns[:, j], "o-", ms=3, label=name)
        if before is not None:
            axes[0].plot(weights[:, 0], np.asarray(before)[:, j], "--", c=line.get_color(), alpha=0.6,
                         label=f"{name} ({before_label})")
    axes[1].plot(weights[:, 0], np.einsum("nd,nd->n", weights, returns), "o-", ms=3, c="tab:green", label="this policy")
    if before is not None:
        axes[1].plot(weights[:, 0], np.einsum("nd,nd->n", weights, np.asarray(before)), "--", c="grey",
                     label=before_label)
        axes[1].legend(fontsize=8)
    axes[0].set_ylabel("mean return over episodes (sum over an episode)")
    axes[1].set_ylabel("utility omega . V")
    for ax in axes:
        ax.set_xlabel(f"omega_0 ({objectives[0]})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return save(fig, path)

"""Sweep and solver figures (Figs. 10, 11, 15, 16, 18, 20; Sec. 5.1; N and seed studies).

Per-flight figures (Figs. 8, 9, 12-14, 17) come from :mod:`tools.sim.figures` (written by
the workers). Here: metric-vs-parameter curves from the rows of runs.csv; several
replicates of a point are drawn as their mean with a 95 % t-interval band.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import paper  # noqa: E402
from .stats import t_interval, wilson  # noqa: E402

LABELS = {"sse": "SSE (m)", "mse": "MSE (m$^2$)", "mdba": "MDBA (m)", "danger_time_max": "longest time in danger (s)"}


def _xy(rows, x, metric, agent=None):
    """x values and (mean, low, high) of ``metric`` (one agent, or the max over agents)."""
    xs = sorted({r[x] for r in rows})
    out = []
    for v in xs:
        vals = [np.atleast_1d(r[metric]) for r in rows if r[x] == v]
        vals = [a[agent] if agent is not None else np.nanmax(a) for a in vals]
        out.append(t_interval(vals))
    return np.array(xs, float), np.array(out)


def _curve(ax, rows, x, metric, label, agent=None, floor=None, **kw):
    """The mean of ``metric`` against ``x`` with its 95 % band; ``floor``: the band is clipped
    there (a distance or an error cannot be negative)."""
    xs, ci = _xy(rows, x, metric, agent)
    if floor is not None:
        ci = np.maximum(ci, floor)
    (line,) = ax.plot(xs, ci[:, 0], lw=1.2, label=label, **kw)
    if np.any(ci[:, 2] > ci[:, 1]):
        ax.fill_between(xs, ci[:, 1], ci[:, 2], color=line.get_color(), alpha=0.2, lw=0)
    return line


def _per_agent(ax, rows, x, metric):
    n = max(np.atleast_1d(r[metric]).size for r in rows)
    for i in range(n):
        _curve(ax, [r for r in rows if np.atleast_1d(r[metric]).size > i], x, metric, f"UAV {i + 1}", agent=i)


def _finish(fig, path: Path) -> Path:
    for ax in fig.axes:
        ax.grid(alpha=0.3)
        if ax.get_yscale() == "symlog":
            ax.set_ylim(bottom=0.0)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def error_sweep(rows, x, title, r_d, path, metrics=("sse", "mse")):
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.6), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        _per_agent(ax, rows, x, m)
        if m == "sse":
            ax.axhline(r_d, color="k", ls=":", lw=1, label=f"r_d = {r_d:g} m")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("sigma (m)" if x == "sigma_pos" else x)
        ax.set_ylabel(LABELS[m])
    fig.suptitle(title, fontsize=10)
    return _finish(fig, path)


def mdba_sweep(by_variant: dict, title, path, r_s=3.0, sse_rows=None, r_d=7.0, sse_title=None):
    n = 2 if sse_rows is not None else 1
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 3.6), squeeze=False)
    ax = axes[0, 0]
    for v, rows in by_variant.items():
        line = _curve(ax, rows, "sigma_pos", "mdba", v)
        hit = sorted({r["sigma_pos"] for r in rows if r["collision"]})
        if hit:
            ys = [np.mean([r["mdba"] for r in rows if r["sigma_pos"] == s]) for s in hit]
            ax.plot(hit, ys, "x", color=line.get_color(), ms=5)
    ax.axhline(r_s, color="r", ls="--", lw=1, label=f"r_s = {r_s:g} m (x: collision)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("sigma (m)")
    ax.set_ylabel(LABELS["mdba"])
    if sse_rows is not None:
        _per_agent(axes[0, 1], sse_rows, "sigma_pos", "sse")
        axes[0, 1].axhline(r_d, color="k", ls=":", lw=1, label=f"r_d = {r_d:g} m")
        axes[0, 1].set_yscale("symlog", linthresh=1.0)
        axes[0, 1].set_xlabel("sigma (m)")
        axes[0, 1].set_ylabel(LABELS["sse"])
        if sse_title:
            axes[0, 1].set_title(sse_title, fontsize=9)
    fig.suptitle(title, fontsize=10)
    return _finish(fig, path)


def agents_figure(rows, path, r_s=3.0):
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    _curve(axes[0], rows, "n_agents", "mdba", "MDBA", floor=0.0)
    axes[0].axhline(r_s, color="r", ls="--", lw=1, label=f"r_s = {r_s:g} m")
    _curve(axes[1], rows, "n_agents", "sse", "max SSE over agents", floor=0.0)
    ns = sorted({r["n_agents"] for r in rows})
    rates = np.array([wilson(sum(bool(r["collision"]) for r in rows if r["n_agents"] == n),
                             sum(r["n_agents"] == n for r in rows)) for n in ns])
    axes[2].errorbar(ns, rates[:, 0], yerr=[rates[:, 0] - rates[:, 1], rates[:, 2] - rates[:, 0]], fmt="o-",
                     capsize=3, label="collision rate (Wilson 95 %)")
    for ax, yl in zip(axes, ("MDBA (m)", "SSE (m)", "collision rate")):
        ax.set_xlabel("N agents")
        ax.set_ylabel(yl)
        ax.set_xticks(ns)                      # whole fleets only (no N = 3.5 ticks)
    axes[0].set_ylim(bottom=0.0)
    axes[1].set_yscale("symlog", linthresh=1.0)
    fig.suptitle("Collision scenario with N agents (mean, 95 % CI over replicates)", fontsize=10)
    return _finish(fig, path)


def seeds_figure(by_variant: dict, path, r_s=3.0):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for k, (v, rows) in enumerate(by_variant.items()):
        y = [r["mdba"] for r in rows]
        axes[0].plot(np.full(len(y), k) + np.linspace(-0.15, 0.15, len(y)), y, "o", ms=3, alpha=0.7)
        p, lo, hi = wilson(sum(bool(r["collision"]) for r in rows), len(rows))
        axes[1].errorbar([k], [p], yerr=[[p - lo], [hi - p]], fmt="o", capsize=4)
    for ax in axes:
        ax.set_xticks(range(len(by_variant)), list(by_variant))
    axes[0].axhline(r_s, color="r", ls="--", lw=1, label=f"r_s = {r_s:g} m")
    axes[0].set_ylabel("MDBA (m), one dot per seed")
    axes[1].set_ylabel("collision rate (Wilson 95 %)")
    axes[1].set_ylim(-0.05, 1.05)
    fig.suptitle("Swap with the mirror symmetry broken (sigma_psi = 1e-3 rad)", fontsize=10)
    return _finish(fig, path)


def solver_figure(solver: dict, path):
    hs = [h for h in (2, 3) if f"h{h}" in solver]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    x = np.arange(len(hs))
    ours = [solver[f"h{h}"]["seconds"] for h in hs]
    per = [solver[f"h{h}"]["seconds_per_restart"] for h in hs]
    axes[0].bar(x - 0.25, ours, 0.25, label="ours, all restarts")
    axes[0].bar(x, per, 0.25, label="ours, per restart")
    axes[0].bar(x + 0.25, [paper.SOLVER["seconds"][h] for h in hs], 0.25, label="paper (MADP JESP)")
    axes[0].set_yscale("log")
    axes[0].set_ylabel("JESP time (s)")
    axes[1].bar(x - 0.15, [solver[f"h{h}"]["value"] for h in hs], 0.3, label="ours (JESP)")
    axes[1].bar(x + 0.15, [paper.SOLVER["value"]] * len(hs), 0.3, label="paper: 'optimized value of 0'")
    axes[1].axhline(0, color="k", lw=0.8)
    axes[1].set_ylabel("policy value (Eq. 1)")
    for ax in axes:
        ax.set_xticks(x, [f"h = {h}" for h in hs])
    fig.suptitle("Sec. 5.1: policy optimisation", fontsize=10)
    return _finish(fig, path)

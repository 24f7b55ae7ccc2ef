"""Figures of one run of a :class:`tools.sim.engine.SimResult` (paper Figs. 8, 9, 12, 13, 14).

- ``trajectories.png``: true paths in the North-East plane (East on x, North on y), with the
  virtual leader and the end places (Figs. 8, 12), beside the same paths seen from the leader;
- ``formation_error.png``: e_i(t) with the r_d line and the SSE window shaded (Fig. 9);
- ``distances.png``: inter-agent distances with r_s and r_p lines (Fig. 13);
- ``selecting_signal.png``: s_s per agent, -1 = Dec-POMDP, +1 = PID (Fig. 14).
Non-interactive (Agg backend).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectories(res, run: int = 0, ax=None):
    """Paths in the North-East plane (Figs. 8, 12); alone on ``ax``, or beside :func:`plot_relative`."""
    fig = None
    if ax is None:
        fig, (ax, ax_rel) = plt.subplots(1, 2, figsize=(12, 5.6))
        plot_relative(res, run, ax_rel)
    pos = res.rec["pos"][run]                           # (Tr, N, 3)
    ax.plot(res.ref_pos[:, 1], res.ref_pos[:, 0], "k--", lw=1, label="reference")
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 1], pos[:, i, 0], lw=1.2, label=f"UAV {i + 1}")
        ax.plot(pos[0, i, 1], pos[0, i, 0], "o", color=ax.lines[-1].get_color(), ms=4)
        ax.plot(res.x_bar[-1, i, 1], res.x_bar[-1, i, 0], "x", color=ax.lines[-2].get_color())
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_title(f"{res.scenario.name}, {res.method}: North-East trajectories")
    ax.axis("equal")
    ax.legend(fontsize=8)
    return fig


def plot_relative(res, run: int = 0, ax=None):
    """Paths seen from the virtual leader: (right, forward) of psi_r, with the r_r circle.

    A 12 km straight flight hides a 15 m formation in the North-East plane; in the leader's
    frame the formation, its convergence and the swap of Sec. 5.3 are visible.
    """
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.5, 6))
    pos = res.rec["pos"][run][:, :, :2]                 # (Tr, N, 2) NE
    d = pos - res.ref_pos[:, None, :2]
    db = res.x_bar - res.ref_pos[:, None, :2]
    c, s = np.cos(res.ref_psi)[:, None], np.sin(res.ref_psi)[:, None]

    def frame(v):                                       # NE offset -> (right, forward)
        return -s * v[..., 0] + c * v[..., 1], c * v[..., 0] + s * v[..., 1]

    right, fwd = frame(d)
    b_right, b_fwd = frame(db)
    r_r = res.scenario.formation.r_r
    th = np.linspace(0, 2 * np.pi, 181)
    ax.plot(r_r * np.cos(th), r_r * np.sin(th), color="0.7", lw=0.8, label=f"r_r = {r_r:g} m")
    ax.plot(0, 0, "k+", ms=10, label="virtual leader")
    for i in range(pos.shape[1]):
        ln, = ax.plot(right[:, i], fwd[:, i], lw=1.0, label=f"UAV {i + 1}")
        ax.plot(right[0, i], fwd[0, i], "o", color=ln.get_color(), ms=4)
        ax.plot(b_right[-1, i], b_fwd[-1, i], "x", color=ln.get_color(), ms=8)
    ax.set_xlabel("right of the leader's heading (m)")
    ax.set_ylabel("ahead of the leader (m)")
    ax.set_title("seen from the virtual leader (o start, x final place)")
    ax.axis("equal")
    ax.legend(fontsize=8)
    return fig


def plot_formation_error(res, run: int = 0, ax=None, sse_window: float | None = None):
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 4))
    step = max(1, res.t.size // 20000)
    for i in range(res.n_agents):
        ax.plot(res.t[::step], res.e[run, ::step, i], lw=1, label=f"UAV {i + 1}")
    fm = res.scenario.formation
    ax.axhline(fm.r_d, color="k", ls=":", lw=1, label=f"r_d = {fm.r_d:g} m")
    band = res.metric_params().band
    ax.axhline(band, color="0.4", ls="--", lw=0.8, label=f"settling band {band:g} m")
    w = res.scenario.metrics.sse_window if sse_window is None else sse_window
    ax.axvspan(res.t[-1] - w, res.t[-1], color="0.9", zorder=0, label="SSE window")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("e_i = ||x̄_i - x_i|| (m)")
    ax.set_title("Formation error")
    ax.legend(fontsize=8)
    return fig


def plot_distances(res, run: int = 0, ax=None):
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 4))
    step = max(1, res.t.size // 20000)
    for p, (i, j) in enumerate(res.pairs):
        ax.plot(res.t[::step], res.d[run, ::step, p], lw=1, label=f"UAV {i + 1}-{j + 1}")
    fm = res.scenario.formation
    ax.axhline(fm.r_s, color="r", ls="--", lw=1, label=f"r_s = {fm.r_s:g} m")
    ax.axhline(fm.r_p, color="orange", ls=":", lw=1, label=f"r_p = {fm.r_p:g} m")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("||x_i - x_j|| (m)")
    ax.set_title(f"Inter-agent distances (MDBA {float(res.d[run].min()):.2f} m)")
    ax.legend(fontsize=8)
    return fig


def plot_selecting_signal(res, run: int = 0):
    n = res.n_agents
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.2 + 1.0 * n), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes[i, 0]
        ax.step(res.gt, res.s_s[run, :, i], where="post", lw=1)
        ax.set_ylim(-1.3, 1.3)
        ax.set_yticks([-1, 1])
        ax.set_yticklabels(["DecPOMDP", "PID"], fontsize=7)
        ax.set_ylabel(f"UAV {i + 1}", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title("Selecting signal s_s")
    return fig


def write_figures(res, out_dir, run: int = 0) -> list[Path]:
    """Write the four PNGs of ``run`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_save(plot_trajectories(res, run), out / "trajectories.png"),
            _save(plot_formation_error(res, run), out / "formation_error.png"),
            _save(plot_distances(res, run), out / "distances.png"),
            _save(plot_selecting_signal(res, run), out / "selecting_signal.png")]

"""Figures of one run of a :class:`tools.sim.engine.SimResult` (paper Figs. 8, 9, 12, 13, 14),
written by ``fleet-sim --out DIR`` and ``fleet-launch`` alike into ``DIR/figures/``.

- ``trajectories.png``: the paths seen from the virtual leader (the formation, its convergence
  and the changes of places), beside the true paths in the North-East plane, the latter's axes
  sized to the flight (Figs. 8, 12);
- ``altitude.png``: altitude of every aircraft over time, the formation altitude, the safe
  method's altitude layers and the changes of places marked; below it a side view of each
  change (leader-frame position across the move against altitude: who passes over whom);
- ``formation_error.png``: e_i(t) with the r_d line and the SSE window shaded (Fig. 9);
- ``distances.png``: inter-agent distances with r_s and r_p lines (Fig. 13);
- ``selecting_signal.png``: s_s per agent, -1 = Dec-POMDP, +1 = PID (Fig. 14);
- ``sweep.png`` (:func:`write_sweep`, ``fleet-sim --sigma a:b:n``): MDBA and SSE of every run
  against sigma.
Log axes are labelled at 1, 2, 5 per decade. Non-interactive (Agg backend).

Up to :data:`NAMED` aircraft each has a colour of the tab10 cycle and a legend entry; a larger
fleet is coloured along one colour map by its number, with a colour bar "UAV 1 .. N" in place of
N legend entries, and its selecting signal is one image (agents by time) instead of N panels.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


NAMED = 10          #: fleets up to this size get one legend entry per aircraft
FLEET_CMAP = "turbo"


def fleet_colours(n: int) -> list:
    """A colour per aircraft: the tab10 cycle up to :data:`NAMED`, else :data:`FLEET_CMAP`
    sampled by aircraft number (neighbouring numbers get neighbouring colours)."""
    if n <= NAMED:
        return [f"C{i % 10}" for i in range(n)]
    cmap = plt.get_cmap(FLEET_CMAP)
    return [cmap(0.05 + 0.9 * i / (n - 1)) for i in range(n)]


def uav_label(i: int, n: int):
    """The legend label of aircraft ``i`` (0-based): named in a small fleet, none in a large one
    (its colour bar says which is which)."""
    return f"UAV {i + 1}" if n <= NAMED else None


def fleet_colourbar(ax, n: int) -> None:
    """The colour bar "UAV 1 .. N" of a fleet larger than :data:`NAMED` (nothing for a small one)."""
    if n <= NAMED:
        return
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import BoundaryNorm, ListedColormap
    norm = BoundaryNorm(np.arange(0.5, n + 1.5), n)
    sm = ScalarMappable(norm=norm, cmap=ListedColormap(fleet_colours(n)))
    cb = ax.figure.colorbar(sm, ax=ax, pad=0.01, fraction=0.04)
    cb.set_label("UAV", fontsize=8)
    cb.set_ticks(sorted({1, *range(5, n + 1, 5), n}))
    cb.ax.tick_params(labelsize=7)


def _where(n: int) -> str:
    """Legend placement: matplotlib's best spot for a small fleet; a fixed corner for a large one
    (searching thousands of points for the best spot is slow)."""
    return "best" if n <= NAMED else "upper right"


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _log_ticks(ax, axis: str = "y") -> None:
    """Readable ticks on a symlog axis (linthresh 1): 0, 1, 2, 5, 10, 20, 50, ... labelled."""
    from matplotlib.ticker import FuncFormatter, SymmetricalLogLocator
    a = ax.yaxis if axis == "y" else ax.xaxis
    a.set_major_locator(SymmetricalLogLocator(base=10, linthresh=1.0, subs=(1.0, 2.0, 5.0)))
    a.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    a.set_minor_locator(SymmetricalLogLocator(base=10, linthresh=1.0, subs=tuple(float(k) for k in range(1, 10))))


def _sized_to(ax, east, north, margin: float = 0.06) -> None:
    """Axis limits that hold the flight with a margin; equal scales when the flight's extent
    allows it in a roughly square panel, else each axis to its data (said in the labels)."""
    e0, e1, n0, n1 = np.nanmin(east), np.nanmax(east), np.nanmin(north), np.nanmax(north)
    span_e, span_n = max(e1 - e0, 1.0), max(n1 - n0, 1.0)
    ratio = span_n / span_e
    if 1 / 3 <= ratio <= 3:              # the data's limits, one of them widened to keep 1:1
        ax.margins(margin)
        ax.set_aspect("equal", adjustable="datalim")
        return
    ax.set_xlim(e0 - margin * span_e, e1 + margin * span_e)
    ax.set_ylim(n0 - margin * span_n, n1 + margin * span_n)
    # a long straight flight: a 1:1 panel would be one line; each axis to its data, said
    ax.set_title(ax.get_title() + f"\n(axes not to scale: {'East' if ratio > 1 else 'North'} "
                 f"exaggerated {ratio if ratio > 1 else 1 / ratio:.0f}x)", fontsize=9)


def plot_trajectories(res, run: int = 0, ax=None):
    """Paths in the North-East plane (Figs. 8, 12), sized to the flight; alone on ``ax``, or to
    the right of :func:`plot_relative` (the leader-frame panel first: that is where the
    formation shows)."""
    fig = None
    if ax is None:
        fig, (ax_rel, ax) = plt.subplots(1, 2, figsize=(12.5, 5.8), gridspec_kw={"width_ratios": [1.0, 1.15]})
        plot_relative(res, run, ax_rel)
    pos = res.rec["pos"][run]                           # (Tr, N, 3)
    n = pos.shape[1]
    col = fleet_colours(n)
    ax.plot(res.ref_pos[:, 1], res.ref_pos[:, 0], "k--", lw=1, label="reference")
    for i in range(n):
        ax.plot(pos[:, i, 1], pos[:, i, 0], lw=1.2 if n <= NAMED else 0.8, color=col[i], label=uav_label(i, n))
        ax.plot(pos[0, i, 1], pos[0, i, 0], "o", color=col[i], ms=4 if n <= NAMED else 2.5)
        ax.plot(res.x_bar[-1, i, 1], res.x_bar[-1, i, 0], "x", color=col[i], ms=6 if n <= NAMED else 4)
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_title(f"{res.scenario.name}, {res.method}: North-East trajectories")
    _sized_to(ax, np.concatenate([pos[:, :, 1].ravel(), res.ref_pos[:, 1]]),
              np.concatenate([pos[:, :, 0].ravel(), res.ref_pos[:, 0]]))
    ax.legend(fontsize=8, loc=_where(n))
    fleet_colourbar(ax, n)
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
    fm = res.scenario.formation
    if fm.offsets is None:
        r_r = fm.r_r
        th = np.linspace(0, 2 * np.pi, 181)
        ax.plot(r_r * np.cos(th), r_r * np.sin(th), color="0.7", lw=0.8, label=f"r_r = {r_r:.4g} m")
    else:
        pl = fm.places()
        ax.plot(pl[:, 0], pl[:, 1], "o", mfc="none", color="0.6", ms=9, label="places")
    ax.plot(0, 0, "k+", ms=10, label="virtual leader")
    n = pos.shape[1]
    col = fleet_colours(n)
    for i in range(n):
        ax.plot(right[:, i], fwd[:, i], lw=1.0 if n <= NAMED else 0.7, color=col[i], label=uav_label(i, n))
        ax.plot(right[0, i], fwd[0, i], "o", color=col[i], ms=4 if n <= NAMED else 2.5)
        ax.plot(b_right[-1, i], b_fwd[-1, i], "x", color=col[i], ms=8 if n <= NAMED else 5)
    ax.set_xlabel("right of the leader's heading (m)")
    ax.set_ylabel("ahead of the leader (m)")
    ax.set_title("seen from the virtual leader (o start, x final place)")
    ax.axis("equal")
    ax.legend(fontsize=8, loc=_where(n))
    if fig is not None:
        fleet_colourbar(ax, n)           # beside the trajectories, one bar serves both panels
    return fig


def plot_formation_error(res, run: int = 0, ax=None, sse_window: float | None = None):
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 4))
    step = max(1, res.t.size // 20000)
    n = res.n_agents
    col = fleet_colours(n)
    for i in range(n):
        ax.plot(res.t[::step], res.e[run, ::step, i], lw=1 if n <= NAMED else 0.6, color=col[i], label=uav_label(i, n))
    fm = res.scenario.formation
    ax.axhline(fm.r_d, color="k", ls=":", lw=1, label=f"r_d = {fm.r_d:g} m")
    band = res.metric_params().band
    ax.axhline(band, color="0.4", ls="--", lw=0.8, label=f"settling band {band:g} m")
    w = res.scenario.metrics.sse_window if sse_window is None else sse_window
    ax.axvspan(res.t[-1] - w, res.t[-1], color="0.9", zorder=0, label="SSE window")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylim(bottom=0.0)
    _log_ticks(ax)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("e_i = ||x̄_i - x_i|| (m)")
    ax.set_title("Formation error")
    ax.legend(fontsize=8, loc=_where(n))
    fleet_colourbar(ax, n)
    return fig


def _fault_bands(ax, res) -> None:
    """Shade the windows in which an agent's process is down (the scenario's faults)."""
    from agent.scenario_specs import down_windows
    for k, (a, t0, t1, how) in enumerate(down_windows(res.scenario.faults, res.n_agents)):
        ax.axvspan(t0, min(t1, float(res.t[-1])), color="r", alpha=0.08, zorder=0,
                   label=f"UAV {a + 1} down ({'killed' if how != 'resume' else 'frozen'})")


def plot_distances(res, run: int = 0, ax=None):
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 4))
    step = max(1, res.t.size // 20000)
    d = res.d[run]
    shown = range(len(res.pairs))
    if len(res.pairs) > 10:          # a legend of 45 pairs hides the plot: the 5 closest named
        shown = np.argsort(d.min(axis=0))[:5]
        for p in range(len(res.pairs)):
            if p not in shown:
                ax.plot(res.t[::step], d[::step, p], lw=0.5, color="0.75",
                        label=f"the other {len(res.pairs) - 5} pairs" if p == min(set(range(len(res.pairs))) - set(shown)) else None)
    for p in shown:
        i, j = res.pairs[p]
        ax.plot(res.t[::step], d[::step, p], lw=1, label=f"UAV {i + 1}-{j + 1}")
    _fault_bands(ax, res)
    fm = res.scenario.formation
    ax.axhline(fm.r_s, color="r", ls="--", lw=1, label=f"r_s = {fm.r_s:g} m")
    ax.axhline(fm.r_p, color="orange", ls=":", lw=1, label=f"r_p = {fm.r_p:g} m")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylim(bottom=0.0)
    _log_ticks(ax)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("||x_i - x_j|| (m)")
    ax.set_title(f"Inter-agent distances (MDBA {float(res.d[run].min()):.2f} m)")
    ax.legend(fontsize=8, loc=_where(res.n_agents))
    return fig


def plot_selecting_signal(res, run: int = 0):
    """s_s per agent (Fig. 14): one step panel each up to :data:`NAMED` agents, else one image
    (agents by time, Dec-POMDP / PID in two colours)."""
    n = res.n_agents
    if n > NAMED:
        from matplotlib.colors import ListedColormap
        fig, ax = plt.subplots(figsize=(9, 1.5 + 0.08 * n))
        im = ax.imshow(res.s_s[run].T, aspect="auto", interpolation="nearest", origin="lower",
                       cmap=ListedColormap(["C1", "C0"]), vmin=-1, vmax=1,
                       extent=(float(res.gt[0]), float(res.gt[-1]), 0.5, n + 0.5))
        cb = fig.colorbar(im, ax=ax, ticks=[-0.5, 0.5], pad=0.01, fraction=0.04)
        cb.ax.set_yticklabels(["DecPOMDP", "PID"], fontsize=7)
        ax.set_yticks(sorted({1, *range(5, n + 1, 5), n}))
        ax.set_ylabel("UAV")
        ax.set_xlabel("t (s)")
        ax.set_title("Selecting signal s_s")
        return fig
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


def _leader_frame(res, pos_ne):
    """NE positions (T, N, 2) -> (right, ahead) of the virtual leader's heading, (T, N) each."""
    d = pos_ne - res.ref_pos[:, None, :2]
    c, s = np.cos(res.ref_psi)[:, None], np.sin(res.ref_psi)[:, None]
    return -s * d[..., 0] + c * d[..., 1], c * d[..., 0] + s * d[..., 1]


def _formation_altitude(res) -> float:
    fl = getattr(res.scenario, "fleet", None)
    alt = getattr(fl, "altitude", None)
    return float(alt) if alt is not None else float(-res.ref_pos[0, 2])


def _layers(res) -> list[float]:
    """Altitude offsets of the safe method's layers (+h, -h, +2h, ...; docs/safety.md), [] when
    the flight flies none."""
    sf = getattr(res.scenario, "safety", None)
    if res.method != "safe" or sf is None or not getattr(sf, "layers", False):
        return []
    n_movers = max(2, res.n_agents)
    h = float(sf.layer_h)
    return [k * h for j in range(1, n_movers // 2 + 2) for k in (j, -j)]


def _change_windows(res, t, alt, alt0, changes):
    """Per change of places at t_c: the span around it where some aircraft is off the formation
    altitude by more than 1 m (the layered transit), else t_c - 5 .. t_c + 25 s."""
    out = []
    for k, tc in enumerate(changes):
        t_next = changes[k + 1] if k + 1 < len(changes) else t[-1]
        inside = (t >= tc - 1.0) & (t <= t_next)
        off = inside & (np.abs(alt - alt0) > 1.0).any(axis=1)
        if off.any():
            idx = np.flatnonzero(off)
            lo, hi = t[idx[0]] - 2.0, t[idx[-1]] + 2.0
        else:
            lo, hi = tc - 5.0, tc + 25.0
        out.append((tc, max(lo, t[0]), min(hi, t[-1])))
    return [w for w in out if w[2] > w[1]]


def plot_altitude(res, run: int = 0):
    """Altitude of every aircraft over time (layers and changes of places marked), and under it a
    side view of each change: position across the move in the leader's frame against altitude."""
    from tools.sim.metrics import change_times
    t = np.asarray(getattr(res, "rt", None) if getattr(res, "rt", None) is not None else res.t)
    pos = res.rec["pos"][run]                           # (Tr, N, 3) NED
    alt = -pos[:, :, 2]
    n = pos.shape[1]
    alt0 = _formation_altitude(res)
    changes = [float(c) for c in change_times(res.scenario) if t[0] <= c <= t[-1]]
    windows = _change_windows(res, t, alt, alt0, changes)
    rows = 1 + (1 if windows else 0)
    fig = plt.figure(figsize=(11, 4.2 + 3.6 * (rows - 1)))
    gs = fig.add_gridspec(rows, max(1, len(windows)))
    ax = fig.add_subplot(gs[0, :])
    colours = fleet_colours(n)
    for i in range(n):
        ax.plot(t, alt[:, i], lw=1.1 if n <= NAMED else 0.7, color=colours[i], label=uav_label(i, n))
    ax.axhline(alt0, color="k", lw=0.8, ls="--", label=f"formation {alt0:g} m")
    layers = _layers(res)
    every = max(1, -(-len(layers) // 12))              # at most ~12 layer labels: a large fleet has dozens
    for k, dz in enumerate(layers):
        ax.axhline(alt0 + dz, color="0.6", lw=0.7, ls=":", label="safe layers" if k == 0 else None)
        if (k // 2) % every == 0:
            ax.annotate(f"{dz:+g} m", (t[0], alt0 + dz), xytext=(2, 1), textcoords="offset points",
                        fontsize=7, color="0.4")
    for k, tc in enumerate(changes):
        ax.axvline(tc, color="m", lw=1.0, ls="-.", label="change of places" if k == 0 else None)
    for (tc, lo, hi) in windows:
        ax.axvspan(lo, hi, color="m", alpha=0.06, zorder=0)
    lo_alt, hi_alt = np.nanmin(alt), np.nanmax(alt)
    first = [dz for dz in _layers(res) if abs(dz) == min(map(abs, _layers(res)))]
    lo_alt, hi_alt = min([lo_alt, *(alt0 + dz for dz in first)]), max([hi_alt, *(alt0 + dz for dz in first)])
    pad = max(2.0, 0.1 * (hi_alt - lo_alt))           # the flight and the first layers in view
    ax.set_ylim(min(lo_alt, alt0) - pad, max(hi_alt, alt0) + pad)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("altitude above home (m)")
    ax.set_title(f"{res.scenario.name}, {res.method}: altitude of every aircraft")
    ax.legend(fontsize=7, ncol=min(6, n + 3) if n <= NAMED else 3, loc="upper right")
    fleet_colourbar(ax, n)
    if windows:
        right, ahead = _leader_frame(res, pos[:, :, :2])
        for w, (tc, lo, hi) in enumerate(windows):
            axs = fig.add_subplot(gs[1, w])
            sel = (t >= lo) & (t <= hi)
            moved = np.abs(right[sel][-1] - right[sel][0]) + np.abs(ahead[sel][-1] - ahead[sel][0])
            movers = [i for i in range(n) if moved[i] > 2.0] or list(range(n))
            # the horizontal axis along which the movers' places change most
            span_r = np.ptp(right[sel][:, movers], axis=0).max()
            span_a = np.ptp(ahead[sel][:, movers], axis=0).max()
            x, xlabel = (right, "right of the leader's heading (m)") if span_r >= span_a else \
                (ahead, "ahead of the leader (m)")
            for i in range(n):
                lw, a = (1.6, 1.0) if i in movers else (0.8, 0.35)
                axs.plot(x[sel, i], alt[sel, i], lw=lw, alpha=a, color=colours[i], label=f"UAV {i + 1}")
                axs.plot(x[sel, i][0], alt[sel, i][0], "o", ms=4, color=colours[i], alpha=a)
                axs.plot(x[sel, i][-1], alt[sel, i][-1], "x", ms=7, color=colours[i], alpha=a)
            axs.axhline(alt0, color="k", lw=0.8, ls="--")
            axs.set_xlabel(xlabel)
            axs.set_ylabel("altitude (m)")
            axs.set_title(f"side view of the change at t = {tc:g} s ({lo:.0f}-{hi:.0f} s; o start, x end)",
                          fontsize=9)
    return fig


def write_figures(res, out_dir, run: int = 0) -> list[Path]:
    """Write the PNGs of ``run`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_save(plot_trajectories(res, run), out / "trajectories.png"),
            _save(plot_altitude(res, run), out / "altitude.png"),
            _save(plot_formation_error(res, run), out / "formation_error.png"),
            _save(plot_distances(res, run), out / "distances.png"),
            _save(plot_selecting_signal(res, run), out / "selecting_signal.png")]


def plot_sweep(sigma, summary, params, name: str = "", method: str = ""):
    """MDBA and SSE of every run of a sigma sweep against sigma (``fleet-sim --sigma a:b:n``)."""
    sigma = np.asarray(sigma, float)
    mdba = np.asarray(summary["mdba"], float)
    sse = np.asarray(summary["sse"], float)             # (R, N)
    coll = np.asarray(summary["collision"], bool)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8.5, 7), sharex=True)
    a1.plot(sigma, mdba, "-", color="C0", lw=0.8, alpha=0.6)
    a1.plot(sigma[~coll], mdba[~coll], "o", color="C0", ms=3.5, label="MDBA")
    if coll.any():
        a1.plot(sigma[coll], mdba[coll], "X", color="r", ms=7, label=f"collision ({int(coll.sum())} of {coll.size})")
    a1.axhline(params.r_s, color="r", ls="--", lw=1, label=f"r_s = {params.r_s:g} m")
    a1.axhline(params.r_p, color="orange", ls=":", lw=1, label=f"r_p = {params.r_p:g} m")
    a1.set_ylim(bottom=0.0)
    a1.set_ylabel("MDBA (m)")
    a1.set_title(f"{name}, {method}: sweep of {sigma.size} runs over GPS sigma")
    a1.legend(fontsize=8)
    n = sse.shape[1]
    col = fleet_colours(n)
    for i in range(n):
        a2.plot(sigma, sse[:, i], "o-", ms=2.5, lw=0.7, color=col[i], label=uav_label(i, n))
    a2.set_yscale("symlog", linthresh=1.0)
    a2.set_ylim(bottom=0.0)
    _log_ticks(a2)
    a2.set_xlabel("GPS sigma (m)")
    a2.set_ylabel("SSE (m)")
    if n <= NAMED:
        a2.legend(fontsize=8, ncol=min(5, n))
    fleet_colourbar(a2, n)
    return fig


def write_sweep(sigma, summary, params, out_dir, name: str = "", method: str = "") -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _save(plot_sweep(sigma, summary, params, name, method), out / "sweep.png")

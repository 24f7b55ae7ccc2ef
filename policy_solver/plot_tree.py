"""Draw policy trees like the paper's Fig. 19 (Section 5.5, h = 2): a root action, one edge per
observation labelled ``z``, the child actions below.

For the formation model a node reads ``a`` and ``(beta_v, beta_w)`` of Table 4; for a
``.dpomdp`` model the action name.  Trees of horizon ``h >= 3`` have ``|Z|**(h-1)`` leaves, so:

* at most ``max_depth`` levels are drawn (default 3: root, children, grandchildren);
* below the root level's children, when a ``model`` is given, only branches whose own
  observation history has probability ``>= min_prob`` (default 0.01) under the joint policy
  from b0 are drawn (:func:`~policy_solver.extended_belief.history_probabilities`); a node
  whose children were cut carries a ``+k`` note (k children not drawn).  The first level
  (Fig. 19's level) is always drawn in full.

Uses matplotlib's Agg backend; :func:`plot_policy` writes a PNG (or any format matplotlib knows, by
suffix) through :mod:`policy_solver.output_file` (atomic for a regular file, written through to a
device or FIFO); :func:`check_plot_path` refuses a bad path or format before anything is drawn.
"""
from __future__ import annotations

from pathlib import Path

from .policy import JointPolicy


def _action_label(model, agent: int):
    is_formation = model is None or hasattr(model, "params")
    if is_formation and (model is None or model.n_actions[agent] == 9):
        def label(a):
            return f"{a}\n({a % 3 - 1:+d},{a // 3 - 1:+d})"
        return label
    names = model.actions[agent]
    return lambda a: names[a] if len(names[a]) <= 10 else names[a][:9] + "."


def _obs_label(model, agent: int):
    if model is not None and hasattr(model, "observations") and not hasattr(model, "params"):
        names = model.observations[agent]
        return lambda z: names[z] if len(names[z]) <= 8 else names[z][:7] + "."
    return lambda z: f"z={z}"


def visible_nodes(policy: JointPolicy, agent: int, model=None, max_depth: int = 3,
                  min_prob: float = 0.01) -> list[list[int]]:
    """Per drawn level t, the history indices drawn (rules of the module docstring)."""
    tree = policy.trees[agent]
    depth = min(max_depth, tree.horizon)
    probs = None
    if model is not None and depth > 2:
        from .extended_belief import history_probabilities
        probs = history_probabilities(model, policy, agent, depth - 1)
    levels = [[0]]
    for t in range(1, depth):
        kids = [q * tree.n_obs + z for q in levels[-1] for z in range(tree.n_obs)]
        if t >= 2 and probs is not None:
            if t >= len(probs):
                break
            kids = [q for q in kids if probs[t][q] >= min_prob]
        if not kids:
            break
        levels.append(kids)
    return levels


def _layout(levels: list[list[int]], n_obs: int) -> dict[tuple[int, int], float]:
    """x position of each drawn node: leaves evenly spaced, parents centred over their children."""
    pos: dict[tuple[int, int], float] = {}
    deepest = len(levels) - 1
    drawn = [set(l) for l in levels]
    counter = [0.0]

    def place(t: int, q: int) -> float:
        kids = [q * n_obs + z for z in range(n_obs)] if t < deepest else []
        kids = [c for c in kids if c in drawn[t + 1]]
        if not kids:
            x = counter[0]
            counter[0] += 1.0
        else:
            xs = [place(t + 1, c) for c in kids]
            x = (xs[0] + xs[-1]) / 2
        pos[(t, q)] = x
        return x

    place(0, 0)
    return pos


def plot_format(path) -> str:
    """The image format of ``path`` by its suffix (no suffix: png); OutputError if matplotlib lacks it."""
    from matplotlib.backend_bases import FigureCanvasBase

    from .output_file import OutputError

    fmt = Path(path).suffix[1:].lower() or "png"
    known = FigureCanvasBase.get_supported_filetypes()
    if fmt not in known:
        raise OutputError(f"--plot: unknown image format {fmt!r} of {str(path)!r} "
                          f"(choose from {', '.join(sorted(known))})")
    return fmt


def check_plot_path(path) -> None:
    """Raise OutputError (one line) when ``path`` cannot take a picture: bad format or target."""
    from .output_file import check_target

    plot_format(path)
    check_target(path, "--plot")


def plot_policy(policy: JointPolicy, path, *, agents=None, model=None, max_depth: int = 3,
                min_prob: float = 0.01, title: str | None = None) -> Path:
    """Draw the trees of ``agents`` (default: all, side by side) into ``path``; returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = list(range(policy.n_agents)) if agents is None else [int(a) for a in agents]
    layouts = []
    for k in agents:
        levels = visible_nodes(policy, k, model, max_depth, min_prob)
        layouts.append((k, levels, _layout(levels, policy.trees[k].n_obs)))
    widths = [max(x for x in pos.values()) + 1 for _, _, pos in layouts]
    depth = max(len(lv) for _, lv, _ in layouts)
    fig, axes = plt.subplots(1, len(agents), figsize=(max(4.0, 0.75 * sum(widths) + 1.5), 1.4 + 1.6 * depth),
                             squeeze=False, gridspec_kw={"width_ratios": widths})
    for ax, (k, levels, pos) in zip(axes[0], layouts):
        tree = policy.trees[k]
        alab, zlab = _action_label(model, k), _obs_label(model, k)
        drawn = [set(l) for l in levels]
        for (t, q), x in pos.items():
            y = -t
            if t + 1 < len(levels):
                hidden = 0
                for z in range(tree.n_obs):
                    c = q * tree.n_obs + z
                    if c not in drawn[t + 1]:
                        hidden += 1
                        continue
                    xc = pos[(t + 1, c)]
                    ax.plot([x, xc], [y, y + -1], color="0.55", lw=0.8, zorder=1)
                    ax.text(x + 0.62 * (xc - x), y - 0.62, zlab(z), fontsize=7, ha="center", va="center",
                            color="tab:blue", bbox=dict(fc="white", ec="none", pad=0.3), zorder=2)
                if hidden:
                    ax.text(x, y - 0.33, f"+{hidden}", fontsize=6, ha="center", color="0.4")
            ax.text(x, y, alab(int(tree.actions[t][q])), fontsize=8, ha="center", va="center", zorder=3,
                    bbox=dict(boxstyle="round,pad=0.3", fc="#fff4d6" if t == 0 else "white", ec="0.3"))
        ax.set_xlim(-0.7, max(pos.values()) + 0.7)
        ax.set_ylim(-len(levels) + 0.4, 0.6)
        ax.set_title(f"agent {k + 1}", fontsize=10)
        ax.axis("off")
    if title is None:
        title = f"policy trees, h = {policy.horizon}" + ("" if depth >= policy.horizon else
                                                          f" (first {depth} levels)")
        if model is not None and hasattr(model, "params"):
            title += "   node: a (beta_v, beta_w), Table 4"
        if (model is not None and not model.reward_depends_on_action and depth >= policy.horizon
                and policy.horizon >= 2):
            title += "\nlast level: parent's action (cannot change the value under R(s))"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    import io

    from .output_file import write_bytes

    fmt = plot_format(path)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format=fmt)
    plt.close(fig)
    write_bytes(path, buf.getvalue(), "--plot")
    return Path(path)

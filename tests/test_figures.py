"""The figures a user reads: altitude and the side view of the swap, the trajectory panels, log
ticks, the sweep summary (fleet-sim as the README runs it, figures looked at through matplotlib)."""
from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from tools.sim import cli, figures  # noqa: E402


@pytest.fixture(scope="module")
def swap_flight(tmp_path_factory):
    """fleet-sim paper-collision (safe, the default) through its swap at t = 150 s."""
    from tools.sim.engine import simulate
    out = tmp_path_factory.mktemp("swap")
    assert cli.main(["paper-collision", "--duration", "175", "--out", str(out)]) == 0
    return simulate("paper-collision", duration=175.0), out


def test_altitude_figure_shows_layers_change_and_side_view(swap_flight):
    res, out = swap_flight
    assert (out / "figures" / "altitude.png").is_file()
    fig = figures.plot_altitude(res)
    top, side = fig.axes
    labels = [ln.get_label() for ln in top.get_lines()]
    assert [f"UAV {i}" for i in (1, 2, 3)] == labels[:3] and "formation 100 m" in labels
    uav = {lab: ln for lab, ln in zip(labels, top.get_lines()) if lab.startswith("UAV")}
    alt1, alt3 = uav["UAV 1"].get_ydata(), uav["UAV 3"].get_ydata()
    # the swap flies on layers: agent 1 climbs about +8 m, agent 3 descends about -8 m
    assert alt1.max() > 106.0 and alt3.min() < 94.0
    layer_ys = {round(float(ln.get_ydata()[0]), 6) for ln in top.get_lines()
                if len(set(ln.get_ydata())) == 1 and len(ln.get_xdata()) == 2}
    assert {92.0, 100.0, 108.0} <= layer_ys, layer_ys
    vlines = [ln for ln in top.get_lines() if ln.get_label() == "change of places"]
    assert len(vlines) == 1 and float(vlines[0].get_xdata()[0]) == 150.0
    # side view: across the move against altitude; the two movers pass 16 m apart vertically
    assert side.get_xlabel() == "right of the leader's heading (m)" and "t = 150 s" in side.get_title()
    movers = [ln for ln in side.get_lines() if ln.get_label() in ("UAV 1", "UAV 3")]
    (x1, z1), (x3, z3) = [(ln.get_xdata(), ln.get_ydata()) for ln in movers]
    assert abs(x1[0]) > 5 and abs(x3[0]) > 5
    assert x1[0] * x1[-1] < 0 and x3[0] * x3[-1] < 0 and x1[0] * x3[0] < 0   # they change sides
    k1, k3 = np.argmin(np.abs(x1)), np.argmin(np.abs(x3))                  # where each crosses 0
    assert z1[k1] - z3[k3] > 12.0, (z1[k1], z3[k3])
    plt.close(fig)


def test_trajectories_leader_frame_first_absolute_sized_to_the_flight(swap_flight):
    res, _ = swap_flight
    fig = figures.plot_trajectories(res)
    rel, ne = fig.axes
    assert rel.get_title().startswith("seen from the virtual leader")
    assert "North-East trajectories" in ne.get_title() and "not to scale" in ne.get_title()
    pos = res.rec["pos"][0]
    (x0, x1), (y0, y1) = ne.get_xlim(), ne.get_ylim()
    span_e, span_n = np.ptp(pos[:, :, 1]), np.ptp(pos[:, :, 0])
    assert x1 - x0 < 1.3 * span_e and y1 - y0 < 1.3 * span_n          # no kilometres of empty axis
    assert x0 <= pos[:, :, 1].min() and x1 >= pos[:, :, 1].max()
    plt.close(fig)


def test_log_axes_have_readable_ticks(swap_flight):
    res, _ = swap_flight
    for plot in (figures.plot_formation_error, figures.plot_distances):
        fig = plot(res)
        ax = fig.axes[0]
        fig.canvas.draw()
        lo, hi = ax.get_ylim()
        shown = [t for t in ax.get_yticks() if lo <= t <= hi]
        labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
        assert len(shown) >= 5 and {"1", "2", "5", "10"} <= set(labels), labels
        plt.close(fig)


def test_sigma_sweep_summary_covers_every_run(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert cli.main(["paper-collision", "--method", "pid", "--duration", "4", "--sigma", "0:2:5",
                     "--out", str(out)]) == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "metrics.json").read_text())
    mdba = np.array(doc["metrics"]["mdba"])
    assert mdba.size == 5 and f"all 5 runs: MDBA min {mdba.min():.3f}" in text
    assert f"collisions {int(np.sum(doc['metrics']['collision']))} of 5" in text
    assert "all 5 runs" in (out / "metrics.txt").read_text()
    assert (out / "figures" / "sweep.png").is_file()
    from tools.sim.engine import simulate
    res = simulate("paper-collision", method="pid", runs=5, duration=4.0, sigma_pos=np.linspace(0, 2, 5))
    fig = figures.plot_sweep(res.sigma_pos, res.metrics(), res.metric_params(), "paper-collision", "pid")
    mdba_ax, sse_ax = fig.axes
    pts = np.concatenate([ln.get_ydata() for ln in mdba_ax.get_lines() if ln.get_label() in ("MDBA",) or
                          ln.get_label().startswith("collision")])
    assert sorted(np.round(pts, 6)) == sorted(np.round(np.asarray(res.metrics()["mdba"]), 6))
    assert len([ln for ln in sse_ax.get_lines() if ln.get_label().startswith("UAV")]) == 3
    plt.close(fig)


def test_distances_of_a_large_fleet_name_the_closest_pairs(tmp_path):
    """N = 10 has 45 pairs: the five closest are named, the others drawn grey under one entry."""
    from agent.shapes import PLACE_SPACING
    from agent.scenario import load_scenario
    from tools.launch.scaled import scaled_scenario
    from tools.sim.engine import simulate
    path = scaled_scenario(load_scenario("paper-collision"), 10, tmp_path / "n10.toml", spacing=PLACE_SPACING)
    res = simulate(str(path), duration=3.0)
    fig = figures.plot_distances(res)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    closest = np.argsort(res.d[0].min(axis=0))[:5]
    assert labels[0] == "the other 40 pairs" and len(labels) == 8, labels
    assert labels[1:6] == [f"UAV {res.pairs[p][0] + 1}-{res.pairs[p][1] + 1}" for p in closest]
    assert len(ax.get_lines()) == 45 + 2                     # every pair drawn, and r_s, r_p
    plt.close(fig)


def test_reproduce_agents_figure_has_no_negative_distance_and_whole_fleet_ticks(tmp_path):
    """reproduce-paper's agents_N figure: the MDBA band is clipped at 0 and the N axis ticks only
    whole fleets, even when the replicates' interval would reach below 0."""
    import matplotlib.pyplot as plt

    from tools.reproduce import plots

    rows = [{"n_agents": n, "mdba": m, "sse": [1.0, 2.0], "collision": m < 3.0}
            for n in (3, 4) for m in (0.05, 9.0, 0.1)]
    captured = {}
    orig = plots._finish
    plots._finish = lambda fig, path: captured.setdefault("fig", fig) and orig(fig, path)
    try:
        plots.agents_figure(rows, tmp_path / "agents_N.png")
    finally:
        plots._finish = orig
    ax = captured["fig"].axes[0]
    assert ax.get_ylim()[0] >= 0.0
    assert all(float(t).is_integer() for t in ax.get_xticks())
    assert (tmp_path / "agents_N.png").is_file()
    plt.close("all")


def test_figures_of_fifty_aircraft_are_coloured_along_a_bar_not_named_fifty_times(tmp_path):
    """``fleet-sim paper-collision --n 50 --out DIR`` (fleet-launch --n 50's ring): one colour-map colour per aircraft and a
    colour bar "UAV" in place of fifty legend entries on every per-aircraft figure, the selecting
    signal one image of agents by time; a fleet of three keeps its named legend."""
    import warnings
    from agent.scenario import load_scenario
    from tools.sim.engine import simulate
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="Creating legend with loc")    # no slow legend search either
        assert cli.main(["paper-collision", "--n", "50", "--duration", "20", "--out", str(tmp_path)]) == 0
    scn = load_scenario(tmp_path / "scenario.toml")                              # fleet-sim --n wrote what it flew
    assert scn.n_agents == 50 and scn.formation.r_r > 150.0
    assert all((tmp_path / "figures" / f).stat().st_size > 10_000 for f in
               ("trajectories.png", "altitude.png", "formation_error.png", "distances.png", "selecting_signal.png"))
    res = simulate(scn, duration=20.0)
    for make in (figures.plot_trajectories, figures.plot_formation_error, figures.plot_altitude):
        fig = make(res)
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        assert legends and max(len(lg.get_texts()) for lg in legends) <= 6          # the references, not 50 UAVs
        bars = [ax for ax in fig.axes if ax.get_ylabel() == "UAV"]
        assert len(bars) == 1 and bars[0].get_ylim() == (0.5, 50.5)                 # one bar, numbers 1..50
        colours = {tuple(np.round(matplotlib.colors.to_rgba(ln.get_color()), 3)) for ax in fig.axes
                   for ln in ax.get_lines() if ln.get_label().startswith("_child") and len(ln.get_xdata()) > 2}
        assert len(colours) == 50                                                    # each aircraft its own
        plt.close(fig)
    fig = figures.plot_selecting_signal(res)
    assert len(fig.axes) == 2 and fig.get_size_inches()[1] < 8.0 and fig.axes[0].get_images()
    plt.close(fig)
    small = figures.plot_formation_error(simulate("paper-collision", duration=5.0))
    assert [t.get_text() for t in small.axes[0].get_legend().get_texts()][:3] == ["UAV 1", "UAV 2", "UAV 3"]
    plt.close(small)

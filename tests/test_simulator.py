"""tools.sim: determinism, batch == runs one by one, the peer network, the CLI, and the paper's
checks on the shipped guidance (Secs. 5.2, 5.3)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from agent.scenario import load_scenario
from tools.sim import cli
from tools.sim.engine import simulate
from tools.sim.network import PeerNetwork
from simplant.sensors import RunStreams

FIELDS = ("e", "d", "z", "s_s", "e_d", "action")


def places(scn, t=0.0):
    """The target places x̄_i(0) (NED) of ``scn``: the fleet starts in formation."""
    from agent.navigation import formation_offsets

    ref = scn.reference
    f = formation_offsets(scn.thetas_at(t), np.full(scn.n_agents, ref.psi0),
                          np.full(scn.n_agents, scn.formation.r_r))
    pos = np.tile(ref.pos0, (scn.n_agents, 1))
    pos[:, :2] += f
    return pos.tolist()


def quick(duration=4.0, swap=1.0, **over):
    """paper-collision flown from the formation, agents 1 and 3 swapping at ``swap`` s: the
    situation of Sec. 5.3 at t = 150 s (the formation has settled by then) in a few seconds."""
    scn = load_scenario("paper-collision")
    return scn.override({"duration": duration, "formation.swaps": [{"t": swap, "agents": [1, 3]}],
                         "fleet.positions": places(scn), **over})


def same(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS) and \
        all(np.array_equal(a.rec[k], b.rec[k]) for k in a.rec)


def test_same_seed_same_result_and_seed_matters():
    scn = quick(duration=2.0)
    a = simulate(scn, seed=3, sigma_pos=1.0, method="pid")
    b = simulate(scn, seed=3, sigma_pos=1.0, method="pid")
    c = simulate(scn, seed=4, sigma_pos=1.0, method="pid")
    assert same(a, b)
    assert not np.array_equal(a.e, c.e)


@pytest.mark.parametrize("method", ["pid", "hybrid"])
def test_batch_equals_runs_one_by_one(method):
    scn = quick(duration=3.0, **{"network.loss": 0.2})
    sig = [0.0, 0.7, 1.5]
    batch = simulate(scn, runs=3, seed=11, sigma_pos=sig, method=method)
    assert batch.e.shape[0] == 3
    for r in range(3):
        one = simulate(scn, runs=1, seed=11, first_run=r, sigma_pos=sig[r], method=method)
        for f in FIELDS:
            assert np.array_equal(getattr(one, f)[0], getattr(batch, f)[r]), (r, f)
    assert not np.array_equal(batch.e[1], batch.e[2])


def test_noise_free_runs_are_identical_and_noise_moves_estimates():
    r = simulate(quick(duration=2.0), runs=2, seed=0, sigma_pos=[0.0, 2.0], method="pid")
    err = r.rec["pos_hat"] - r.rec["pos"]
    assert np.all(err[0] == 0)
    # pos_hat is recorded at the fix: its error is the noise, sigma = 2 m per axis
    assert np.std(err[1]) == pytest.approx(2.0, rel=0.1)


def test_network_range_loss_and_delay():
    # out of range (r_c = 16 m; in formation the agents are 21-28 m apart): nobody heard
    r = simulate(quick(**{"formation.r_c": 16.0}), duration=0.5, method="pid")
    assert np.all(r.z[0] == 7)
    # total loss: z = 7 throughout
    r = simulate(quick(**{"network.loss": 1.0}), duration=0.5, method="pid")
    assert np.all(r.z[0] == 7)
    # 50 ms delay at 20 ms steps: first packets seen at step ceil(2.5) = 3
    r = simulate(quick(**{"network.delay": 0.05}), duration=0.5, method="pid")
    assert np.all(r.z[0, :3] == 7) and np.all(r.z[0, 3:] != 7)


def test_network_loss_fraction_and_staleness():
    R, n = 4, 3
    gens = [np.random.default_rng(np.random.SeedSequence(1, spawn_key=(r,))) for r in range(R)]
    net = PeerNetwork(R, n, r_c=150.0, guidance_dt=0.02, loss=0.3, stale_after=0.2,
                      rng=RunStreams(gens, n))
    pos = np.zeros((R * n, 3))
    for k in range(2000):
        net.deliver(k)
        net.send(k, k * 0.02, pos, pos)
    assert net.delivered / net.sent == pytest.approx(0.7, abs=0.02)
    # lossless: the packet of t = 0 arrives at step 1; valid until it is 0.2 s old
    net = PeerNetwork(1, n, r_c=150.0, guidance_dt=0.02, stale_after=0.2)
    net.send(0, 0.0, np.arange(9.0).reshape(3, 3), np.zeros((3, 3)))
    net.deliver(0)
    assert not net.view(0.0)[1].any()
    net.deliver(1)
    peer_pos, valid = net.view(0.2)
    assert valid.all() and np.array_equal(peer_pos[0], [[3, 4, 5], [6, 7, 8]])
    assert np.array_equal(peer_pos[1], [[0, 1, 2], [6, 7, 8]])
    assert not net.view(0.21)[1].any()


def test_cli_json_and_errors(tmp_path, capsys):
    assert cli.main(["paper-collision", "--duration", "1", "--sigma", "0:1:2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)          # exactly one JSON object
    assert doc["runs"] == 2 and doc["sigma_pos"] == [0.0, 1.0]
    assert len(doc["metrics"]["mdba"]) == 2 and len(doc["metrics"]["sse"][0]) == 3
    # a TOML path works, and --out writes metrics and figures
    from importlib import resources
    text = (resources.files("agent") / "scenarios" / "paper-tracking.toml").read_text()
    toml = tmp_path / "short.toml"
    toml.write_text(text.replace("duration = 200.0", "duration = 1.0"))
    out = tmp_path / "out"
    assert cli.main([str(toml), "--method", "pid", "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["method"] == "pid"
    assert {p.name for p in (out / "figures").glob("*.png")} == {
        "trajectories.png", "altitude.png", "formation_error.png", "distances.png", "selecting_signal.png"}
    assert not list(out.glob("*.png"))               # one layout: DIR/figures/, as fleet-launch
    # --set overrides any scenario key with a TOML value (bare words are strings)
    capsys.readouterr()
    assert cli.main(["paper-tracking", "--duration", "1", "--set", "sensors.nav_filter=complementary",
                     "--set", "formation.r_r=20", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runs"] == 1
    assert cli._overrides(["a.b=complementary", "c=20", "d=[1, 2]", "e='x y'"]) == \
        {"a.b": "complementary", "c": 20, "d": [1, 2], "e": "x y"}
    capsys.readouterr()
    for bad in (["no-such-scenario"], ["paper-collision", "--sigma", "x"],
                ["paper-collision", "--method", "magic"], ["paper-collision", "--runs", "0"],
                [str(tmp_path / "missing.toml")], ["paper-collision", "--set", "bogus"],
                ["paper-collision", "--set", "sensors.nav_filter=ekf"],
                ["paper-collision", "--set", "sensors.no_such_key=1"],
                ["paper-collision", "--set", "formation.r_r=-3"]):
        assert cli.main(bad) == 2
        err = capsys.readouterr().err
        assert err.startswith("fleet-sim: error:") and err.count("\n") == 1, err


# ---- the paper's checks with the shipped guidance and policy (Secs. 5.2, 5.3) --------------
core = pytest.importorskip("agent.guidance", reason="guidance core absent")


def test_pid_only_collides_when_agents_swap():
    scn = quick()
    m = simulate(scn, method="pid").metrics()
    assert m["mdba"][0] < scn.formation.r_s
    assert bool(m["collision"][0])


def test_noise_free_swap_is_mirror_symmetric():
    """The Sec. 5.3 fleet is symmetric about the reference's track (theta_1 = 5pi/4 and
    theta_3 = -pi/4 mirror each other, theta_2 = pi/2 is on the axis) and the shipped policy's
    trees for agents 1 and 3 are mirror images (A.1: T_w^3(-1) = T_w^1(+1)). Without noise
    the two agents stay mirror images, so they reach the axis at the same instant and the
    same North: the noise-free crossing is a collision whatever the policy does."""
    r = simulate(quick(), method="hybrid", record_dt=0.02)
    pos = r.rec["pos"][0]                                  # (Tr, N, 3); reference on East = 0
    assert np.max(np.abs(pos[:, 0, 0] - pos[:, 2, 0])) < 1e-3        # same North
    assert np.max(np.abs(pos[:, 0, 1] + pos[:, 2, 1])) < 1e-3        # opposite East
    assert np.max(np.abs(pos[:, 1, 1])) < 1e-3                       # agent 2 on the axis
    assert r.metrics()["mdba"][0] < 0.5


def test_paper_hybrid_collides_and_safe_avoids_when_agents_swap():
    """Finding (docs/findings.md §3): the noise-free Sec. 5.3 swap is mirror-symmetric, so the
    paper's hybrid cannot separate agents 1 and 3 (MDBA ~0.04 m); the safe default layers the
    crossing and keeps every pair beyond r_p."""
    scn = quick()
    assert simulate(scn, method="hybrid").metrics()["mdba"][0] < scn.formation.r_s
    assert simulate(scn, method="safe").metrics()["mdba"][0] >= scn.formation.r_p


def test_plant_without_kernels_flies_through_the_same_loop():
    """JSBSim has no compiled kernels: the loop then runs one guidance step per call and the
    engine flies the plant from Python. Same contract: batch == runs one by one, noise moves
    the estimates, the fleet closes in on its places (27 / 45 / 27 m at the start)."""
    pytest.importorskip("jsbsim")
    scn = load_scenario("paper-tracking").override({"airframe.model": "jsbsim"})
    batch = simulate(scn, method="hybrid", runs=2, sigma_pos=[0.0, 1.0], duration=3.0, seed=4)
    for r in range(2):
        one = simulate(scn, method="hybrid", runs=1, first_run=r, sigma_pos=[0.0, 1.0][r], duration=3.0, seed=4)
        for f in FIELDS:
            assert np.array_equal(getattr(one, f)[0], getattr(batch, f)[r]), (r, f)
    err = batch.rec["pos_hat"] - batch.rec["pos"]
    assert np.all(err[0] == 0) and np.std(err[1]) > 0.5
    assert np.all(batch.e[:, -1].sum(axis=1) < batch.e[:, 0].sum(axis=1) - 5.0)   # the fleet closes in


def test_cli_names_a_deferred_change(capsys):
    """fleet-sim as the README runs it: a swap ordered 10 s after the paper's, before the plan
    has the first swap's movers settled, comes into force later; the human output says so in
    one line and ``--json`` lists each change's ordered and in-force times."""
    swaps = "formation.swaps=[{t = 150.0, agents = [1, 3]}, {t = 160.0, agents = [1, 2]}]"
    assert cli.main(["paper-collision", "--duration", "170", "--set", swaps, "--json"]) == 0
    ch = json.loads(capsys.readouterr().out)["changes"]
    assert [c["ordered"] for c in ch] == [150.0, 160.0] and ch[0]["in_force"] == 150.0
    assert ch[1]["in_force"] > 160.0 + 50.0                      # t_go of the first swap + settle_after
    assert cli.main(["paper-collision", "--duration", "170", "--set", swaps]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if "came into force" in x]
    assert len(lines) == 1 and "ordered at 160 s" in lines[0]
    assert cli.main(["paper-collision", "--duration", "170", "--method", "pid", "--set", swaps, "--json"]) == 0
    assert [c["in_force"] for c in json.loads(capsys.readouterr().out)["changes"]] == [150.0, 160.0]


def test_cli_refuses_a_fleet_too_large_in_one_line_naming_n(capsys, tmp_path, monkeypatch):
    """fleet-sim --n beyond what the safe guidance coordinates: one line naming ``--n`` and the
    reason (not the re-made temporary file), exit 2, and no temporary folder left behind."""
    import atexit
    import tempfile

    at_exit = []
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(atexit, "register", lambda f, *a: at_exit.append((f, a)))
    assert cli.main(["paper-collision", "--n", "64"]) == 2
    err = capsys.readouterr().err
    assert err == "fleet-sim: error: --n 64: the safe guidance coordinates at most 63 (its plan's bit masks)\n"
    assert list(tmp_path.glob("fleet-sim-*"))                 # the re-made scenario's folder, until exit
    for f, a in at_exit:                                      # what the process does when it exits
        f(*a)
    assert not list(tmp_path.glob("fleet-sim-*"))

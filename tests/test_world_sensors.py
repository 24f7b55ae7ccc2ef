"""The world applies the scenario's sensor model (simplant.sensors.Sensors.measure) to what each
vehicle reports (docs/sitl.md, "Sensors"): off = true state as before; noise of the right size;
seeded like the in-process simulator; a noisy lockstep fleet equals ``simulate`` for the seed.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.geo import mavlink_to_ned
from agent.scenario import load_scenario
from simplant.lockstep import ATT, GPI
from simplant.world import World, WorldOptions, sensor_seed
from simplant.world_io import WorldIO



def fly(monkeypatch, scn, periods: int, seed: int = 0, n: int = 3, sensors=None):
    """Drive a socket-free world as lockstep does for ``periods`` guidance periods (no agents:
    the vehicles hold their initial command). Returns (true pos (K,n,3), true psi (K,n), the t_k
    GLOBAL_POSITION_INT and ATTITUDE messages [K][n] each, the world)."""
    sent = []
    monkeypatch.setattr(WorldIO, "emit", lambda self, i, msgs: sent.append(list(msgs)))
    w = World(scn, WorldOptions(n=n, radio_port=None, seed=seed, setpoint_timeout=1e6))
    if sensors is not None:                  # force the sensor path (tests its no-noise output)
        from simplant.sensors import RunStreams
        w.sensors, w._held, w._t_meas = sensors, None, None
        w._sens_rng = RunStreams([np.random.default_rng(sensor_seed(seed))], n)
    pos, psi, gpi, att = [], [], [], []
    for _ in range(periods):
        sts = w.states()
        pos.append([s.pos for s in sts])
        psi.append([s.psi for s in sts])
        sent.clear()
        w.tick(stream_gpi=False, fix=True)
        assert len(sent) == n
        att.append([d[-2] for d in sent])
        gpi.append([d[-1] for d in sent])
        for s in range(w.period_steps):
            if s:
                w.tick(stream_gpi=False)
            w.advance()
    assert all(m.get_msgId() == GPI for r in gpi for m in r)
    assert all(m.get_msgId() == ATT for r in att for m in r)
    return np.array(pos), np.array(psi), gpi, att, w


def fields(msgs):
    return [[(m.get_msgId(), *(getattr(m, f) for f in m.get_fieldnames())) for m in r] for r in msgs]


def reported_ned(gpi, home):
    la = np.array([[m.lat for m in r] for r in gpi])
    lo = np.array([[m.lon for m in r] for r in gpi])
    al = np.array([[m.alt for m in r] for r in gpi])
    return np.asarray(mavlink_to_ned(la, lo, al, home))


# ---------------------------------------------------------------- (1) noise off: unchanged
def test_noise_off_builds_no_sensors_and_reports_the_truth(monkeypatch):
    from simplant.sensors import Sensors
    scn = load_scenario("paper-collision")
    assert scn.sensors.sigma_pos == scn.sensors.sigma_psi == 0 and scn.sensors.nav_filter == "none"
    pos, psi, gpi, att, w = fly(monkeypatch, scn, 50)
    assert w.sensors is None                          # the old path: no Sensors, no draws
    err = np.abs(reported_ned(gpi, w.home) - pos)
    assert err[..., :2].max() < 0.012 and err[..., 2].max() <= 0.0005 + 1e-9   # degE7 / mm only
    np.testing.assert_array_equal([[m.yaw for m in r] for r in att], psi.astype(np.float32))
    # the sensor path with zero noise reports field for field what the old path reports
    _, _, gpi0, att0, w0 = fly(monkeypatch, scn, 50, sensors=Sensors())
    assert w0.sensors is not None
    assert fields(gpi0) == fields(gpi) and fields(att0) == fields(att)


def test_sensors_are_built_only_when_they_change_something():
    from simplant.world import make_sensors
    scn = load_scenario("paper-collision")
    assert make_sensors(scn, 3) is None
    assert make_sensors(scn.override({"sensors.rate": 50.0}), 3) is None      # a fix every period
    for ch in ({"sensors.sigma_pos": 0.5}, {"sensors.sigma_psi": 0.01},
               {"sensors.nav_filter": "complementary"}, {"sensors.rate": 10.0}):
        assert make_sensors(scn.override(ch), 3) is not None, ch


# ---------------------------------------------------------------- (2) noise size
def test_reported_noise_has_the_scenario_sigmas(monkeypatch):
    scn = load_scenario("paper-collision").override({"sensors.sigma_pos": 1.0, "sensors.sigma_psi": 0.02})
    pos, psi, gpi, att, w = fly(monkeypatch, scn, 300)        # 900 reports per axis
    err = (reported_ned(gpi, w.home) - pos).reshape(-1, 3)
    std = err.std(axis=0)
    assert np.all(np.abs(std - 1.0) < 0.08), std               # 1 m per axis (se of std ~2.4 %)
    assert np.all(np.abs(err.mean(axis=0)) < 0.1), err.mean(axis=0)
    yaw = np.array([[m.yaw for m in r] for r in att], dtype=float)
    dpsi = np.angle(np.exp(1j * (yaw - psi))).ravel()
    assert abs(dpsi.std() - 0.02) < 0.0016, dpsi.std()
    hdg = np.radians(np.array([[m.hdg for m in r] for r in gpi]) / 100.0)
    dh = np.angle(np.exp(1j * (hdg - psi))).ravel()
    assert abs(dh.std() - 0.02) < 0.0016, dh.std()
    assert np.corrcoef(dh, dpsi)[0, 1] > 0.99                  # one estimate, two messages
    # velocities stay true: course and speed from (vx, vy) are the true ones (cm/s quantisation)
    vx = np.array([[m.vx for m in r] for r in gpi], dtype=float)
    vy = np.array([[m.vy for m in r] for r in gpi], dtype=float)
    assert np.abs(np.angle(np.exp(1j * (np.arctan2(vy, vx) - psi)))).max() < 1e-3
    v = np.array([[s.v for s in w.states()]])
    assert np.abs(np.hypot(vx, vy)[-1] / 100.0 - v).max() < 0.02


def test_real_time_measures_once_per_guidance_period(monkeypatch):
    """Real-time clock: every streamed GLOBAL_POSITION_INT (the guidance rate) carries a fresh
    estimate, one measurement per period, the same draws as lockstep."""
    scn = load_scenario("paper-collision").override({"sensors.sigma_pos": 1.0})
    sent = []
    monkeypatch.setattr(WorldIO, "emit", lambda self, i, msgs: sent.append(list(msgs)))
    w = World(scn, WorldOptions(n=3, radio_port=None, seed=5, setpoint_timeout=1e6))
    gpi = []
    for _ in range(100):                                  # 1 s of physics steps
        sent.clear()
        w.tick()
        g = [m for d in sent for m in d if m.get_msgId() == GPI]
        if g:
            assert w.steps % w.period_steps == 0 and len(g) == 3
            gpi.append(g)
        w.advance()
    assert len(gpi) == 50 and w._held.n_fix == 50
    lock = fly(monkeypatch, scn, 50, seed=5)[2]
    pick = lambda rows: [[(m.lat, m.lon, m.alt, m.hdg) for m in r] for r in rows]  # noqa: E731
    assert pick(gpi) == pick(lock)


# ---------------------------------------------------------------- (3) seeds
def test_same_seed_same_reports_other_seed_other(monkeypatch):
    from tools.sim.engine import run_seeds
    for s in (0, 7):
        assert np.array_equal(sensor_seed(s).generate_state(4),
                              run_seeds(s, 1)[0].spawn(2)[0].generate_state(4))
    scn = load_scenario("paper-collision").override({"sensors.sigma_pos": 1.0, "sensors.sigma_psi": 0.02})
    a = fields(fly(monkeypatch, scn, 40, seed=3)[2])
    b = fields(fly(monkeypatch, scn, 40, seed=3)[2])
    c = fields(fly(monkeypatch, scn, 40, seed=4)[2])
    assert a == b
    diff = sum(x != y for ra, rc in zip(a, c) for x, y in zip(ra, rc))
    assert diff == 40 * 3, diff                                   # every report differs


# ---------------------------------------------------------------- (4) lockstep == simulator, noisy
def test_noisy_lockstep_sitl_matches_in_process_simulator(tmp_path):
    from agent_helpers import assert_agents_match_simulator, run_to_end, start_fleet
    from tools.sim.engine import simulate
    src = (Path(__file__).parents[1] / "agent" / "scenarios" / "paper-collision.toml").read_text()
    assert src.count("sigma_pos = 0.0 ") == 1
    path = tmp_path / "noisy.toml"
    path.write_text(src.replace("sigma_pos = 0.0 ", "sigma_pos = 0.05 "))
    assert load_scenario(path).sensors.sigma_pos == 0.05
    duration, n = 12.0, 3
    # no ADS-B: the in-process simulator has no second channel (ADS-B reports the true state)
    world, agents, _ = start_fleet(tmp_path, n, True, duration, scenario=path,
                                   extra_world=("--seed", "0", "--adsb-rate", "0"))
    run_to_end(world, agents)
    summary = json.loads((tmp_path / "world.out").read_text().strip().splitlines()[-1])
    assert summary["periods"] == 600 and summary["seed"] == 0

    res = simulate(path, sigma_pos=0.05, seed=0, duration=duration, record_dt=0.02)
    noise = np.linalg.norm(res.rec["pos_hat"][0] - res.rec["pos"][0], axis=-1)
    assert 0.05 < noise.mean() < 0.1                              # the simulator's run is noisy
    # the agent's estimate is the simulator's pos_hat to the degE7 / mm quantisation and its
    # effect on the commands (the altitude command reads the cm/s climb rate: 3.9 cm seen); with
    # --seed 1 it is 0.28-0.30 m
    logs = assert_agents_match_simulator(tmp_path / "agents", res, n, 600, ref="pos_hat", atol_pos=0.05)
    for i, log in enumerate(logs):
        assert np.linalg.norm(log["est"] - res.rec["pos"][0, :600, i], axis=1).mean() > 0.05   # not the truth


def test_world_start_up_does_not_step_a_stateful_plant():
    """The world loads its compiled kernels before its first step on copies (World._compile);
    JSBSim keeps the aircraft state in its FDMs, so it must not be stepped there: after the
    world is built its aircraft are still at simulated time 0 and at their initial places."""
    pytest.importorskip("jsbsim")
    from agent.scenario import load_scenario
    from simplant.world import World, WorldOptions

    scn = load_scenario("paper-tracking").override({"airframe.model": "jsbsim"})
    w = World(scn, WorldOptions(n=3, base_port=0, port_step=1))
    assert [f.get_sim_time() for f in w.af._fdms] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(w.true_positions(), np.asarray(scn.fleet.positions, float), atol=1e-6)

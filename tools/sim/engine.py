"""In-process simulator: R independent runs of an N-agent fleet in one vectorised loop.

Per guidance step k (t_k = k * guidance_dt), for all B = R * N agents at once (Fig. 5):
sensors (GPS/heading fix, :mod:`simplant.sensors`) -> peer link (deliver, then view N_i,
:mod:`tools.sim.network`) -> ``agent.guidance.guidance_step`` -> broadcast own estimate ->
the plant (:mod:`simplant.airframes`) flies U = [v_cmd, omega_cmd, alt_cmd] for
guidance_dt / dt RK4 steps at dt (zero-order hold on the command).

Randomness: run r (0-based; ``first_run`` shifts it) uses ``SeedSequence(seed,
spawn_key=(r,))``, the r-th child of ``SeedSequence(seed)``, split again into a sensor and a
network stream. A batch therefore equals its runs flown one by one.

Recorded (:class:`SimResult`): at every plant step the formation error e_i(t) and the pair
distances (float32, what the metrics need at full rate); at every guidance step z, s_s, e_d,
the action; every ``record_dt`` the states, estimates and commands (for the figures).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from agent.navigation import formation_offsets
from agent.reference import reference_trajectory
from agent.scenario import Scenario, load_scenario
from simplant.airframes import make_airframe
from simplant.sensors import RunStreams, Sensors

from . import guidance_api
from .metrics import MetricParams, pair_distances, pairs, summarize
from .network import PeerNetwork

REC_KEYS = ("pos", "pos_hat", "psi", "psi_hat", "v", "omega", "phi", "v_cmd", "omega_cmd",
            "alt_cmd", "e_psi")


@dataclass
class SimResult:
    """Time series of one batch; leading axis = run. See the module docstring."""

    scenario: Scenario
    method: str
    seed: int
    first_run: int
    sigma_pos: np.ndarray            # (R,)
    t: np.ndarray                    # (T,) plant times 0..duration
    e: np.ndarray                    # (R, T, N) formation error, float32
    d: np.ndarray                    # (R, T, P) pair distances, float32
    gt: np.ndarray                   # (Tg,) guidance times
    z: np.ndarray                    # (R, Tg, N) int8
    s_s: np.ndarray                  # (R, Tg, N) int8
    e_d: np.ndarray                  # (R, Tg, N) float32
    action: np.ndarray               # (R, Tg, N) int8 (-1 where the PID acts)
    rt: np.ndarray                   # (Tr,) recording times
    rec: dict = field(default_factory=dict)   # REC_KEYS -> (R, Tr, N[, 3]) float32
    mode: np.ndarray | None = None            # (R, Tg, N) int8: 0 PID, 1 policy, 2 heuristic flying
    ref_pos: np.ndarray | None = None         # (Tr, 3)
    ref_psi: np.ndarray | None = None         # (Tr,)
    x_bar: np.ndarray | None = None           # (Tr, N, 2) target places, NE
    wall_s: float = 0.0
    timing: dict = field(default_factory=dict)  # seconds in guidance / plant (+ metrics rows)
    net_stats: dict = field(default_factory=dict)

    @property
    def runs(self) -> int:
        return self.e.shape[0]

    @property
    def n_agents(self) -> int:
        return self.e.shape[2]

    @property
    def pairs(self) -> list[tuple[int, int]]:
        return pairs(self.n_agents)

    def metric_params(self, **over) -> MetricParams:
        """Thresholds from the scenario (r_d, r_p, r_s, [metrics] table), overridable."""
        f, m = self.scenario.formation, self.scenario.metrics
        kw = dict(r_d=f.r_d, r_p=f.r_p, r_s=f.r_s, sse_window=m.sse_window,
                  settle_band=m.settle_band)
        kw.update({k: v for k, v in over.items() if v is not None})
        return MetricParams(**kw)

    def metrics(self, **over) -> dict:
        """:func:`tools.sim.metrics.summarize` of this batch (arrays with a leading run axis)."""
        return summarize(self.t, self.e, self.d, self.s_s, self.scenario.dt,
                         self.scenario.guidance_dt, self.metric_params(**over), mode=self.mode)


def run_seeds(seed: int, runs: int, first_run: int = 0) -> list[np.random.SeedSequence]:
    """Run r's SeedSequence: the (first_run + r)-th child of SeedSequence(seed)."""
    return [np.random.SeedSequence(int(seed), spawn_key=(first_run + r,)) for r in range(runs)]


def _per_run(value, runs: int, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(runs, float(a))
    if a.shape != (runs,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{what} must be a number >= 0 or {runs} of them, got {value!r}")
    return a


def prepare_scenario(scenario, method=None, duration=None) -> Scenario:
    """Load by name/path and apply the method and duration overrides."""
    scn = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    changes = {}
    if method is not None and method != scn.guidance.method:
        changes["guidance.method"] = method
    if duration is not None and float(duration) != scn.duration:
        changes["duration"] = float(duration)
    return scn.override(changes) if changes else scn


def simulate(scenario, method: str | None = None, runs: int = 1, seed: int = 0,
             sigma_pos=None, sigma_psi=None, duration: float | None = None,
             first_run: int = 0, record_dt: float = 0.1, policy=None,
             progress: bool = False, guidance_impl=None) -> SimResult:
    """Fly ``runs`` independent runs of ``scenario`` (name, path or Scenario) in one batch.

    ``sigma_pos`` / ``sigma_psi`` (scalar or one per run) override the scenario's sensors;
    ``record_dt`` (a multiple of guidance_dt) decimates the figure channels; ``policy`` is
    passed to the guidance (default: the scenario's policy file); ``guidance_impl="stub"``
    flies :class:`tools.sim.guidance_api.StubGuidance` instead of ``agent.guidance``.
    """
    scn = prepare_scenario(scenario, method, duration)
    R, N = int(runs), scn.n_agents
    if R < 1:
        raise ValueError(f"runs = {runs} must be >= 1")
    B, dt, gdt = R * N, scn.dt, scn.guidance_dt
    ratio = int(round(gdt / dt))
    nsteps = int(round(scn.duration / dt))
    n_g = -(-nsteps // ratio)
    rec_every = max(1, int(round(record_dt / gdt)))
    sp = _per_run(scn.sensors.sigma_pos if sigma_pos is None else sigma_pos, R, "sigma_pos")
    sh = _per_run(scn.sensors.sigma_psi if sigma_psi is None else sigma_psi, R, "sigma_psi")

    t = np.arange(nsteps + 1) * dt
    ref = reference_trajectory(scn, t)
    fm = scn.formation
    f_t = formation_offsets(scn.thetas_at(t), ref.psi[:, None], np.full((t.size, N), fm.r_r))
    x_bar = ref.pos[:, None, :2] + f_t                               # (T, N, 2)

    af = make_airframe(scn.airframe)
    fl = scn.fleet
    X = af.init_state(np.tile(fl.positions, (R, 1)), np.tile(fl.headings, R), np.tile(fl.speeds, R))
    seqs = [s.spawn(2) for s in run_seeds(seed, R, first_run)]
    sens_rng = RunStreams([np.random.default_rng(s[0]) for s in seqs], N)
    net_rng = RunStreams([np.random.default_rng(s[1]) for s in seqs], N)
    sensors = Sensors(np.repeat(sp, N), np.repeat(sh, N), scn.sensors.rate)
    nw = scn.network
    net = PeerNetwork(R, N, fm.r_c, gdt, nw.loss, nw.delay, nw.stale_after, net_rng)
    gd = guidance_api.Guidance(scn, B, np.tile(np.arange(N), R), X, af, policy, guidance_impl)

    P = len(pairs(N))
    e = np.empty((R, nsteps + 1, N), np.float32)
    d = np.empty((R, nsteps + 1, P), np.float32)
    z = np.empty((R, n_g, N), np.int8)
    s_s = np.empty((R, n_g, N), np.int8)
    e_d = np.empty((R, n_g, N), np.float32)
    act = np.empty((R, n_g, N), np.int8)
    mode = np.full((R, n_g, N), -1, np.int8)
    n_rec = -(-n_g // rec_every)
    rec = {k: np.empty((R, n_rec, N, 3) if k in ("pos", "pos_hat") else (R, n_rec, N), np.float32)
           for k in REC_KEYS}
    ii, jj = np.triu_indices(N, k=1)

    def errors(i, pos):
        p = pos.reshape(R, N, 3)
        dx = x_bar[i] - p[:, :, :2]
        e[:, i] = np.hypot(dx[..., 0], dx[..., 1])
        dd = p[:, ii] - p[:, jj]
        d[:, i] = np.sqrt(np.einsum("rpk,rpk->rp", dd, dd))

    held = None
    clock = time.perf_counter
    t_guid = t_plant = 0.0
    wall0 = time.perf_counter()
    errors(0, X[:, 0:3])
    tiles = (R, 1)
    it = range(n_g)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc=f"{scn.name} x{R}", unit="step", mininterval=1.0)
    for k in it:
        i0 = k * ratio
        tk = t[i0]
        y = af.outputs(X)
        pos_hat, psi_hat, held = sensors.measure(sens_rng, tk, y["pos"], y["psi"], held)
        net.deliver(k)
        peer_pos, peer_valid = net.view(tk)
        c0 = clock()
        out = gd.step(tk, pos_hat, psi_hat, peer_pos, peer_valid, ref.pos[i0], ref.psi[i0],
                      ref.v[i0], ref.omega[i0], np.tile(f_t[i0], tiles))
        c1 = clock()
        t_guid += c1 - c0
        net.send(k, tk, pos_hat, y["pos"])
        z[:, k] = out.z.reshape(R, N)
        s_s[:, k] = out.s_s.reshape(R, N)
        e_d[:, k] = out.e_d.reshape(R, N)
        a = getattr(out, "action", None)
        act[:, k] = -1 if a is None else np.asarray(a).reshape(R, N)
        md = getattr(out, "mode", None)
        if md is not None:
            mode[:, k] = np.asarray(md).reshape(R, N)
        U = np.stack([out.v_cmd, out.omega_cmd, out.alt_cmd], axis=1)
        if k % rec_every == 0:
            j = k // rec_every
            for key, val in (("pos", y["pos"]), ("pos_hat", pos_hat), ("psi", y["psi"]),
                             ("psi_hat", psi_hat), ("v", y["v"]), ("omega", y["omega"]),
                             ("phi", y["phi"]), ("v_cmd", out.v_cmd),
                             ("omega_cmd", out.omega_cmd), ("alt_cmd", out.alt_cmd),
                             ("e_psi", out.e_psi)):
                rec[key][:, j] = np.asarray(val).reshape(rec[key].shape[:1] + rec[key].shape[2:])
        c0 = clock()
        for s in range(min(ratio, nsteps - i0)):
            X = af.step(X, U, dt)
            errors(i0 + s + 1, X[:, 0:3])
        t_plant += clock() - c0
    wall = time.perf_counter() - wall0
    ridx = np.arange(n_rec) * rec_every * ratio
    return SimResult(scenario=scn, method=scn.guidance.method, seed=int(seed), first_run=first_run,
                     sigma_pos=sp, t=t, e=e, d=d, gt=t[np.arange(n_g) * ratio], z=z, s_s=s_s,
                     e_d=e_d, action=act, mode=None if np.all(mode == -1) else mode, rt=t[ridx], rec=rec, ref_pos=ref.pos[ridx],
                     ref_psi=ref.psi[ridx], x_bar=x_bar[ridx], wall_s=wall,
                     timing={"guidance": t_guid, "plant": t_plant,
                             "sensors_network_rec": wall - t_guid - t_plant},
                     net_stats={"sent": net.sent, "delivered": net.delivered})

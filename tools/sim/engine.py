"""In-process simulator: R independent runs of an N-agent fleet in one vectorised loop.

Per guidance step k (t_k = k * guidance_dt), for all B = R * N agents at once (Fig. 5):
sensors (GPS/heading fix, :mod:`simplant.sensors`) -> peer link (deliver, then view N_i,
:mod:`tools.sim.network`) -> the guidance (``agent.guidance.guidance_row`` per agent) ->
broadcast own estimate -> the plant (:mod:`simplant.airframes`) flies U = [v_cmd, omega_cmd,
alt_cmd] for guidance_dt / dt RK4 steps at dt (zero-order hold on the command).

Randomness: run r (0-based; ``first_run`` shifts it) uses ``SeedSequence(seed,
spawn_key=(r,))``, the r-th child of ``SeedSequence(seed)``, split again into a sensor and a
network stream. A batch therefore equals its runs flown one by one.

Recorded (:class:`SimResult`): at every plant step the formation error e_i(t) and the pair
distances (float32, what the metrics need at full rate); at every guidance step z, s_s, e_d,
the action; every ``record_dt`` the states, estimates and commands (for the figures).

Speed (bench/bench_sim.py; bench/regress_sim.py compares with the numpy core): the time loop
is compiled (tools/sim/loop.py) and calls the compiled laws of agent/, simplant/ and
tools/sim/network.py, 256 guidance steps per call; e_i and the pair distances are computed a
chunk of plant steps at a time from buffered true positions; per-step records go to
time-major buffers, transposed once at the end. ``workers > 1`` flies contiguous chunks of
runs in child processes and joins them (a batch equals its runs flown one by one, so the
joined result is the same).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from agent.inputs import leader
from agent.records import INPUT, OUTPUT, PAIR, empty
from agent.traffic import intruder_positions, intruder_rows
from simplant.wind import mean_wind, turbulence
from agent.scenario import Scenario, load_scenario
from simplant.airframes import PLANT_PARAMS, law_index, make_airframe
from simplant.mavlink_vehicle import HEADING_HOLD_GAIN, VehicleConfig
from simplant.sensors import RunStreams, Sensors

from . import guidance_api
from .metrics import MetricParams, change_times, pairs, summarize
from .loop import GuidanceBank, Plant, Recorder, fly_chunk, truth_rows
from .faults import FaultSchedule
from .network import PeerNetwork

_CHUNK = 256   # guidance steps per chunk of precomputed inputs / deferred error rows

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
    safety: np.ndarray | None = None          # (R, Tg, N) int8: bit 0 filter changed the command, bit 1 encounter
    ref_pos: np.ndarray | None = None         # (Tr, 3)
    ref_psi: np.ndarray | None = None         # (Tr,)
    x_bar: np.ndarray | None = None           # (Tr, N, 2) target places, NE
    wall_s: float = 0.0
    timing: dict = field(default_factory=dict)  # seconds in guidance / plant (+ metrics rows)
    net_stats: dict = field(default_factory=dict)
    dq: np.ndarray | None = None              # (R, T, N, K) 3-D distance of each agent to each intruder, float32

    @property
    def traffic_min(self) -> np.ndarray:
        """(R,) the smallest 3-D distance of any fleet aircraft to any intruder (inf: none)."""
        if self.dq is None or self.dq.shape[-1] == 0:
            return np.full(self.runs, np.inf)
        return self.dq.min(axis=(1, 2, 3)).astype(float)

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
                         self.scenario.guidance_dt, self.metric_params(**over), mode=self.mode,
                         safety=self.safety, changes=change_times(self.scenario))


@dataclass(frozen=True)
class FleetStarts:
    """Per-run initial fleets: ``positions (R, N, 3)`` NED, ``headings (R, N)``, ``speeds (R, N)``."""
    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray

    @classmethod
    def checked(cls, s, R: int, N: int) -> "FleetStarts":
        out = cls(np.asarray(s.positions, float).reshape(R, N, 3), np.asarray(s.headings, float).reshape(R, N),
                  np.asarray(s.speeds, float).reshape(R, N))
        for name in ("positions", "headings", "speeds"):
            if not np.all(np.isfinite(getattr(out, name))):
                raise ValueError(f"starts.{name}: not finite")
        if np.any(out.speeds <= 0):
            raise ValueError("starts.speeds must be > 0")
        return out

    def slice(self, a: int, b: int) -> "FleetStarts":
        return FleetStarts(self.positions[a:b], self.headings[a:b], self.speeds[a:b])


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
             progress: bool = False, workers: int = 1, starts: FleetStarts | None = None,
             encounter=None) -> SimResult:
    """Fly ``runs`` independent runs of ``scenario`` (name, path or Scenario) in one batch.

    ``sigma_pos`` / ``sigma_psi`` (scalar or one per run) override the scenario's sensors;
    ``record_dt`` (a multiple of guidance_dt) decimates the figure channels; ``policy`` is
    passed to the guidance (default: the scenario's policy file). ``workers > 1`` splits the
    runs into that many contiguous chunks flown in child processes (:func:`simulate_parallel`);
    the result is the same, bit for bit, as ``workers=1``. ``starts`` gives every run its own
    initial fleet (:class:`FleetStarts`; default: the scenario's ``[fleet]`` for all);
    ``encounter`` replaces the encounter policy (an ``agent.records.Policy``; tools/encounter_model.py).
    """
    scn = prepare_scenario(scenario, method, duration)
    R, N = int(runs), scn.n_agents
    if R < 1:
        raise ValueError(f"runs = {runs} must be >= 1")
    if starts is not None:
        starts = FleetStarts.checked(starts, R, N)
    if int(workers) > 1 and R > 1:
        return simulate_parallel(scn, runs=R, seed=seed, sigma_pos=sigma_pos, sigma_psi=sigma_psi,
                                 first_run=first_run, record_dt=record_dt, policy=policy,
                                 workers=int(workers), starts=starts, encounter=encounter)
    B, dt, gdt = R * N, scn.dt, scn.guidance_dt
    ratio = int(round(gdt / dt))
    nsteps = int(round(scn.duration / dt))
    n_g = -(-nsteps // ratio)
    rec_every = max(1, int(round(record_dt / gdt)))
    sp = _per_run(scn.sensors.sigma_pos if sigma_pos is None else sigma_pos, R, "sigma_pos")
    sh = _per_run(scn.sensors.sigma_psi if sigma_psi is None else sigma_psi, R, "sigma_psi")

    t = np.arange(nsteps + 1) * dt
    lead = leader(scn, t)                                            # the reference and the plan
    fm = scn.formation
    x_bar = lead.pos[:, None, :2] + lead.f                           # (T, N, 2)

    af = make_airframe(scn.airframe)
    fl = scn.fleet
    if starts is None:
        X0 = (np.tile(fl.positions, (R, 1)), np.tile(fl.headings, R), np.tile(fl.speeds, R))
    else:
        X0 = (starts.positions.reshape(R * N, 3), starts.headings.reshape(-1), starts.speeds.reshape(-1))
    seqs = [s.spawn(3) for s in run_seeds(seed, R, first_run)]
    own_air = getattr(af, "own_air", False) and not scn.wind.calm      # JSBSim flies its own air
    if own_air:
        af.set_air(mean_wind(scn.wind.speed, scn.wind.from_deg), scn.wind.turbulence,
                   [int(s[2].generate_state(1, np.uint32)[0]) % (1 << 31) + i for s in seqs for i in range(N)])
    X = np.ascontiguousarray(af.init_state(*X0), dtype=float)
    sens_rng = RunStreams([np.random.default_rng(s[0]) for s in seqs], N)
    net_rng = RunStreams([np.random.default_rng(s[1]) for s in seqs], N)
    air_rng = RunStreams([np.random.default_rng(s[2]) for s in seqs], N + 1)  # the turbulence's: each aircraft's, the fleet's
    sn = scn.sensors
    sensors = Sensors(np.repeat(sp, N), np.repeat(sh, N), sn.rate, nav_filter=sn.nav_filter,
                      filter_tau=sn.filter_tau, sigma_vel=sn.sigma_vel)
    nw = scn.network
    traffic = intruder_rows(scn, gdt)
    net = PeerNetwork(R, N, fm.r_c, gdt, nw.loss, nw.delay, nw.stale_after, net_rng,
                      burst=(nw.burst_enter, nw.burst_exit, nw.burst_loss),
                      partition=None if nw.partition is None else (nw.partition[0] - 1, *nw.partition[1:]),
                      adsb_rate=nw.adsb_rate, adsb_loss=nw.adsb_loss,
                      adsb_keys=[int(s[1].generate_state(1, np.uint64)[0]) for s in seqs], traffic=traffic,
                      radio=nw)
    guid = guidance_api.Guidance(scn, B, np.tile(np.arange(N), R), X, af, policy)

    P = len(pairs(N))
    T = nsteps + 1
    n_rec = -(-n_g // rec_every)
    # time-major buffers (one row per step), transposed at the end
    e_tm = np.empty((T, R, N), np.float32)
    K = traffic.shape[0]
    dq_tm = np.empty((T, R, N, K), np.float32)
    d_tm = np.empty((T, R, P), np.float32)
    z_tm = np.empty((n_g, B), np.int8)
    s_tm = np.empty((n_g, B), np.int8)
    ed_tm = np.empty((n_g, B), np.float32)
    act_tm = np.empty((n_g, B), np.int8)
    mode_tm = np.full((n_g, B), -1, np.int8)
    safe_tm = np.zeros((n_g, B), np.int8)
    rec3 = np.empty((n_rec, B, 2, 3), np.float32)                   # pos, pos_hat
    rec1 = np.empty((n_rec, B, len(REC_KEYS) - 2), np.float32)      # the scalar channels
    ii, jj = np.triu_indices(N, k=1)

    # true positions of every plant step since the last flush; e and d are computed from
    # them a chunk at a time (element-wise, as one step at a time)
    chunk = _CHUNK
    pos_buf = np.empty((chunk * ratio + 1, B, 3))
    i_buf = 0                                                        # plant index of pos_buf[0]

    def flush(n_buf):
        nonlocal i_buf
        if n_buf:
            truth_rows(pos_buf[:n_buf].reshape(n_buf, R, N, 3), x_bar[i_buf:i_buf + n_buf], ii, jj,
                       e_tm[i_buf:i_buf + n_buf], d_tm[i_buf:i_buf + n_buf])
            if K:
                q = intruder_positions(traffic, t[i_buf:i_buf + n_buf])                # (n, K, 3)
                dd = pos_buf[:n_buf].reshape(n_buf, R, N, 1, 3) - q[:, None, None, :, :]
                dq_tm[i_buf:i_buf + n_buf] = np.sqrt((dd * dd).sum(axis=-1))
            i_buf += n_buf

    model = law_index(af)
    p = af.params_record if model >= 0 else np.full(1, np.nan, PLANT_PARAMS)   # flown by the caller
    wind = scn.wind
    if model < 0 and not wind.calm and not own_air:
        raise ValueError(f"wind: the {scn.airframe.model!r} plant flies no [wind] (yf22, zhang and jsbsim do)")
    gusty = wind.turbulence != "none" and not own_air
    air = turbulence(wind, B, float(np.mean(fl.speeds)), float(fl.altitude), gdt,
                     _air_draws(air_rng, 1)[0] if gusty else None, rows_per_run=N)
    if gusty:
        air_rng.advance("normal", 5, 1)
    plant = Plant(model, X, p, np.zeros((B, 7)),
                  np.zeros((B, 3)), t, dt, ratio, pos_buf, np.zeros((B, 3)), np.zeros(B), np.full((B, 3), np.nan),
                  VehicleConfig.setpoint_timeout, HEADING_HOLD_GAIN, np.tile(air.mean, (B, 1)), air, gusty)
    faults = FaultSchedule(scn, gdt, n_g)
    rx = sensors.receivers(B)
    used = np.zeros(2, np.int64)
    enc = guid.encounter_arrays() if encounter is None else encounter
    gd = GuidanceBank(guid.records, guid.policy_arrays(), enc, guid.state,
                      empty(PAIR, net.link.table.shape),
                      empty(INPUT, B), net.link.table, empty(OUTPUT, B), gdt)
    s_noisy = sensors.noisy
    rec = Recorder(z_tm, s_tm, ed_tm, act_tm, mode_tm, safe_tm, rec_every, rec3, rec1)

    wall0 = time.perf_counter()
    pos_buf[0] = X[:, 0:3]
    n_buf = 1
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_g, desc=f"{scn.name} x{R}", unit="step", mininterval=1.0)
    k = 0
    while k < n_g:
        faults.apply(k, net.link, gd, plant, guid.params)
        k_end = min(k + chunk, n_g, faults.next_after(k)) if model >= 0 else k + 1
        if model < 0:                                # the loop's plant outputs, from Python
            yd = af.outputs(X)
            y = plant.y
            y[:, 0:3] = yd["pos"]
            y[:, 3], y[:, 4], y[:, 5], y[:, 6] = yd["psi"], yd["v"], yd["omega"], yd["phi"]
        s_noise = sens_rng.window("normal", sensors.width, k_end - k) if s_noisy else np.zeros((R, 1, 1))
        a_noise = _air_draws(air_rng, _samples(k, k_end, air.every)) if gusty else np.zeros((1, R, (N + 1) * 5))
        n_buf, k_next = fly_chunk(k, k_end, plant, n_buf, rx, s_noise, net.link, net.uniforms(k_end - k),
                                  gd, lead, rec, used, a_noise)
        if gusty:
            air_rng.advance("normal", 5, _samples(k, k_next, air.every))
        if s_noisy:
            sens_rng.advance("normal", sensors.width, int(used[0]))
        if used[1]:
            net_rng.advance("uniform", net.per_row, int(used[1]))
        if k_next < 0:
            raise ValueError(f"method {scn.guidance.method!r} needs a policy, got None")
        if model < 0:                                # a plant without compiled kernels
            i0 = k * ratio
            ns = min(ratio, nsteps - i0)
            af.fly(X, plant.U.copy(), dt, ns, pos_buf[n_buf:n_buf + ns])
            n_buf += ns
            if own_air:
                plant.W[:] = af.wind()                # the air JSBSim flew in: what the air data report
        if model >= 0 or n_buf > chunk * ratio - ratio or k_next >= n_g:
            flush(n_buf)
            n_buf = 0
        if bar is not None:
            bar.update(k_next - k)
        k = k_next
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall0

    def runs_first(a, split=True):
        """Time-major (steps, B, ...) [or (steps, R, K) with split=False] -> (R, steps, N, ...)."""
        if split:
            a = a.reshape(a.shape[0], R, N, *a.shape[2:])
        return np.ascontiguousarray(np.swapaxes(a, 0, 1))

    e, d, dq = runs_first(e_tm, False), runs_first(d_tm, False), runs_first(dq_tm, False)
    del e_tm, d_tm
    z, s_s, e_d, act, mode, safety = (runs_first(a) for a in (z_tm, s_tm, ed_tm, act_tm, mode_tm, safe_tm))
    rec = {"pos": runs_first(rec3[:, :, 0]), "pos_hat": runs_first(rec3[:, :, 1])}
    for c, key in enumerate(REC_KEYS[2:]):
        rec[key] = runs_first(rec1[:, :, c])
    ridx = np.arange(n_rec) * rec_every * ratio
    return SimResult(scenario=scn, method=scn.guidance.method, seed=int(seed), first_run=first_run,
                     sigma_pos=sp, t=t, e=e, d=d, gt=t[np.arange(n_g) * ratio], z=z, s_s=s_s,
                     e_d=e_d, action=act, mode=mode, safety=safety, rt=t[ridx], rec=rec, ref_pos=lead.pos[ridx],
                     ref_psi=lead.psi[ridx], x_bar=x_bar[ridx], wall_s=wall,
                     timing={"loop": wall},
                     dq=dq, net_stats={"sent": net.sent, "delivered": net.delivered,
                                "adsb_heard": int(net.link.adsb_counts[0]), "adsb_taken": int(net.link.adsb_counts[1]),
                                "views": int(net.link.views[0]), "stale_views": int(net.link.views[1]),
                                **channel_stats(net.link.ch)})


def channel_stats(ch) -> dict:
    """The shared channel's counts (tools/sim/radio.py): broadcasts due at the agents' rates,
    frames on air, collided, dropped (never on air)."""
    return {"broadcasts": int(ch.counts[3]), "on_air": int(ch.counts[0]), "collided": int(ch.counts[1]),
            "dropped": int(ch.counts[2])}


def _samples(k0: int, k1: int, every: int) -> int:
    """How many gust samples guidance steps ``k0 .. k1 - 1`` take (those with ``k % every == 0``)."""
    return max(-(-k1 // every) - -(-k0 // every), 0)


def _air_draws(rng, n: int) -> np.ndarray:
    """``(n, R, (N + 1) * 5)``: the turbulence's standard normals of the next ``n`` gust samples
    (simplant/wind.py ``gust_rows``), each run from its own stream."""
    return np.ascontiguousarray(rng.window("normal", 5, n)[:, :n].transpose(1, 0, 2))


def _simulate_chunk(kw: dict) -> SimResult:
    return simulate(**kw)


def simulate_parallel(scenario, runs: int, workers: int = 2, seed: int = 0, sigma_pos=None,
                      sigma_psi=None, first_run: int = 0, starts=None, **kw) -> SimResult:
    """:func:`simulate` with the runs split into ``workers`` contiguous chunks, one process each.

    Run r of the batch uses the streams of run ``first_run + r`` whatever chunk flies it, and
    a batch equals its runs flown one by one, so the joined result equals ``simulate(...,
    workers=1)`` bit for bit. ``wall_s`` is the parent's wall time (process start, transfer
    and join included); ``timing`` sums the children's splits.
    """
    import multiprocessing as mp

    scn = prepare_scenario(scenario)
    R = int(runs)
    sp = _per_run(scn.sensors.sigma_pos if sigma_pos is None else sigma_pos, R, "sigma_pos")
    sh = _per_run(scn.sensors.sigma_psi if sigma_psi is None else sigma_psi, R, "sigma_psi")
    bounds = np.linspace(0, R, min(int(workers), R) + 1).round().astype(int)
    jobs = [dict(scenario=scn, runs=int(b - a), seed=seed, sigma_pos=sp[a:b], sigma_psi=sh[a:b],
                 first_run=first_run + int(a), workers=1, starts=None if starts is None else starts.slice(a, b), **kw)
            for a, b in zip(bounds[:-1], bounds[1:])]
    wall0 = time.perf_counter()
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else None)
    with ctx.Pool(len(jobs)) as pool:
        parts = pool.map(_simulate_chunk, jobs, chunksize=1)
    return join_results(parts, wall=time.perf_counter() - wall0)


def join_results(parts: list[SimResult], wall: float | None = None) -> SimResult:
    """Concatenate SimResults of consecutive run chunks (same scenario and settings)."""
    first = parts[0]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts], axis=0)
    def joined(name, fill):
        arrs = [getattr(p, name) for p in parts]
        if all(a is None for a in arrs):
            return None
        return np.concatenate([np.full(p.z.shape, fill, np.int8) if a is None else a for p, a in zip(parts, arrs)],
                              axis=0)

    mode, safety = joined("mode", -1), joined("safety", 0)
    timing = {k: sum(p.timing.get(k, 0.0) for p in parts) for k in first.timing}
    net = {k: sum(p.net_stats.get(k, 0) for p in parts) for k in first.net_stats}
    return SimResult(scenario=first.scenario, method=first.method, seed=first.seed,
                     first_run=first.first_run, sigma_pos=cat("sigma_pos"), t=first.t, e=cat("e"),
                     d=cat("d"), gt=first.gt, z=cat("z"), s_s=cat("s_s"), e_d=cat("e_d"),
                     action=cat("action"), rt=first.rt,
                     rec={k: np.concatenate([p.rec[k] for p in parts], axis=0) for k in first.rec},
                     mode=mode, safety=safety, ref_pos=first.ref_pos, ref_psi=first.ref_psi, x_bar=first.x_bar,
                     wall_s=sum(p.wall_s for p in parts) if wall is None else wall,
                     timing=timing, net_stats=net, dq=cat("dq"))

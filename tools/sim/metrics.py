"""Flight metrics of the paper's Sec. 5 (Tables 5-8), each defined precisely (docs/metrics.md).

Arrays carry any leading axes (runs, ...), then time, then agent or pair:
``e (..., T, N)`` formation errors, ``d (..., T, P)`` pair distances, ``s_s (..., Tg, N)``.
Samples are uniform in time (plant step ``dt`` for e and d, ``guidance_dt`` for s_s); a
sample stands for the interval of length dt that starts at it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from itertools import combinations

import numpy as np


@dataclass
class MetricParams:
    """Windows and thresholds. The paper gives r_d, r_p, r_s; it does not give the SSE window
    or the settling band: ``sse_window`` (s, the final stretch of the flight averaged for the
    SSE) and ``settle_band`` (m; None = r_d, the paper's "formation achieved" radius)."""

    r_d: float = 7.0
    r_p: float = 5.0
    r_s: float = 3.0
    sse_window: float = 30.0
    settle_band: float | None = None
    mse_start: float = 0.0

    @property
    def band(self) -> float:
        return self.r_d if self.settle_band is None else float(self.settle_band)


def pairs(n: int) -> list[tuple[int, int]]:
    """Agent pairs (i, j), i < j, in the order pair_distances uses."""
    return list(combinations(range(n), 2))


def formation_error(x_bar: np.ndarray, x: np.ndarray) -> np.ndarray:
    """e_i(t) = ||x̄_i(t) - x_i(t)|| in the horizontal (North-East) plane, true positions."""
    dx = np.asarray(x_bar)[..., :2] - np.asarray(x)[..., :2]
    return np.hypot(dx[..., 0], dx[..., 1])


def pair_distances(pos: np.ndarray) -> np.ndarray:
    """||x_i - x_j|| (3-D, true positions) for every pair i < j: (..., N, 3) -> (..., P)."""
    pos = np.asarray(pos)
    ii, jj = np.triu_indices(pos.shape[-2], k=1)
    return np.linalg.norm(pos[..., ii, :] - pos[..., jj, :], axis=-1)


def sse(t: np.ndarray, e: np.ndarray, window: float) -> np.ndarray:
    """Steady-state error: the mean of e_i over the samples with t >= t_end - window."""
    t = np.asarray(t)
    sel = t >= t[-1] - window - 1e-9
    return np.mean(np.asarray(e)[..., sel, :], axis=-2)


def mse(t: np.ndarray, e: np.ndarray, t_start: float = 0.0) -> np.ndarray:
    """Mean squared error: the mean of e_i^2 over the samples with t >= t_start (m^2)."""
    sel = np.asarray(t) >= t_start - 1e-9
    ee = np.asarray(e, dtype=float)[..., sel, :]
    return np.mean(ee * ee, axis=-2)


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> np.ndarray:
    """Settling time: the first sample time after which e_i stays <= band to the end.

    t[k+1] where k is the last sample with e_i > band; t[0] if e_i never exceeds the band;
    NaN if the last sample exceeds it (not settled).
    """
    t = np.asarray(t, dtype=float)
    out_band = np.asarray(e) > band                       # (..., T, N)
    T = t.size
    idx = np.arange(T).reshape((T, 1))
    last = np.max(np.where(out_band, idx, -1), axis=-2)   # (..., N)
    res = np.where(last < 0, t[0], t[np.minimum(last + 1, T - 1)])
    return np.where(last == T - 1, np.nan, res)


def longest_run(mask: np.ndarray, axis: int = -1) -> np.ndarray:
    """Length (in samples) of the longest run of True along ``axis``."""
    m = np.moveaxis(np.asarray(mask, bool), axis, -1)
    T = m.shape[-1]
    if T == 0:
        return np.zeros(m.shape[:-1], dtype=np.int64)
    ar = np.arange(1, T + 1)
    last_false = np.maximum.accumulate(np.where(m, 0, ar), axis=-1)
    return np.max((ar - last_false) * m, axis=-1)


def count_runs(mask: np.ndarray, axis: int = -1) -> np.ndarray:
    """Number of separate runs of True along ``axis`` (activations)."""
    m = np.moveaxis(np.asarray(mask, bool), axis, -1)
    starts = m[..., :1].astype(int)
    return starts[..., 0] + np.sum(m[..., 1:] & ~m[..., :-1], axis=-1)


def agent_danger(d: np.ndarray, n: int, r_p: float) -> np.ndarray:
    """(..., T, N) bool: agent i is in the danger zone when some ||x_i - x_j|| < r_p (Sec. 2)."""
    d = np.asarray(d)
    out = np.zeros(d.shape[:-1] + (n,), bool)
    for p, (i, j) in enumerate(pairs(n)):
        close = d[..., p] < r_p
        out[..., i] |= close
        out[..., j] |= close
    return out


def change_times(scn) -> tuple[float, ...]:
    """The times the scenario's changes of places (swaps and permutations) come into force, in
    order: the scenario's own, or later where the safe guidance's plan defers one until the
    previous change has settled (agent/safe/reconfig.py ``plan``)."""
    from agent.safe.reconfig import change_times as times
    return tuple(b for _, b in times(scn))


def reform_time(t, e, r_d: float, t_change: float) -> np.ndarray:
    """(R,) seconds from ``t_change`` until the formation is re-formed for good: the
    :func:`settling_time` into the ``r_d`` band of the worst agent, over the samples from
    ``t_change`` on (nan when it never settles)."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(e)
    after = t >= t_change
    if not after.any():
        return np.full(e.shape[0], np.nan)
    worst = e[:, after, :].max(axis=-1, keepdims=True)           # (R, T', 1)
    return settling_time(t[after], worst, r_d)[:, 0] - t_change


def summarize(t, e, d, s_s, dt: float, guidance_dt: float, params: MetricParams,
              mode=None, safety=None, changes=()) -> dict:
    """Every metric for arrays with a leading run axis: e (R,T,N), d (R,T,P), s_s (R,Tg,N).

    Returns a dict of numpy arrays (per run, per agent or per run):
    sse, mse, settling_time, settled (R,N); mdba (R,), mdba_pair (R,P) minima per pair;
    collision (R,) bool (some distance < r_s); danger_time_max (R,) longest stretch any agent
    spends in the danger zone (s), danger_time_agent (R,N); decpomdp_time / pid_time (R,N)
    total time with s_s = -1 / +1 (s); decpomdp_longest (R,N) longest s_s = -1 stretch (s);
    decpomdp_activations (R,N) how many separate stretches. With ``mode`` (R,Tg,N), the block
    that actually flew (0 PID, 1 policy, 2 heuristic; GuidanceOutput.mode): flying_pid,
    flying_policy, flying_heuristic (R,N) total times (s). With ``safety`` (R,Tg,N) (bit 0:
    the barrier filter changed the command; bit 1: an encounter was declared; bit 2: the
    filter's program was infeasible and its least-violation fallback acted): filter_fraction,
    alert_fraction, infeasible_fraction (R,N) fractions of guidance steps. With ``changes`` (times
    of the changes of places): reform_time (R,) seconds from the last change until every agent
    stays within r_d (:func:`reform_time`).
    """
    e = np.asarray(e, dtype=float)
    d = np.asarray(d, dtype=float)
    s_s = np.asarray(s_s)
    n = e.shape[-1]
    st = settling_time(t, e, params.band)
    danger = agent_danger(d, n, params.r_p)
    dec = s_s == -1
    return {
        "sse": sse(t, e, params.sse_window),
        "mse": mse(t, e, params.mse_start),
        "settling_time": st,
        "settled": np.isfinite(st),
        "mdba": d.min(axis=(-2, -1)),
        "mdba_pair": d.min(axis=-2),
        "collision": d.min(axis=(-2, -1)) < params.r_s,
        "danger_time_agent": longest_run(danger, axis=-2) * dt,
        "danger_time_max": longest_run(danger, axis=-2).max(axis=-1) * dt,
        "decpomdp_time": dec.sum(axis=-2) * guidance_dt,
        "pid_time": (s_s == 1).sum(axis=-2) * guidance_dt,
        "decpomdp_longest": longest_run(dec, axis=-2) * guidance_dt,
        "decpomdp_activations": count_runs(dec, axis=-2),
        **({} if mode is None else {
            f"flying_{name}": (np.asarray(mode) == code).sum(axis=-2) * guidance_dt
            for code, name in ((0, "pid"), (1, "policy"), (2, "heuristic"))}),
        **({} if safety is None else {
            "filter_fraction": (np.asarray(safety) & 1).astype(bool).mean(axis=-2),
            "alert_fraction": (np.asarray(safety) & 2).astype(bool).mean(axis=-2),
            "infeasible_fraction": (np.asarray(safety) & 4).astype(bool).mean(axis=-2)}),
        **({} if not changes else {"reform_time": reform_time(t, e, params.r_d, changes[-1])}),
    }


def first_within(t: np.ndarray, e: np.ndarray, band: float, t0: float = 0.0,
                 t1: float = np.inf) -> np.ndarray:
    """The first sample time in [t0, t1) at which e_i <= band: (..., T, N) -> (..., N); NaN if none."""
    t = np.asarray(t, dtype=float)
    sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    inside = np.asarray(e)[..., sel, :] <= band
    ts = t[sel]
    if ts.size == 0:
        return np.full(inside.shape[:-2] + inside.shape[-1:], np.nan)
    k = np.argmax(inside, axis=-2)
    return np.where(inside.any(axis=-2), ts[k], np.nan)


def events(t, e, params: MetricParams, swaps=()) -> dict:
    """Did the events the paper's claims are about take place? (docs/metrics.md, "Events")

    ``swaps``: ``(time, (i, j))`` pairs, agents 1-based (the scenario's formation.swaps; each
    switches e of the agents it moves to their new places from its time on). Per run, per agent:

    - ``formed_time`` (R,N): first time e_i <= r_d (the agent reached its place, z_i = 3 of
      Algorithm 1); NaN if never;
    - ``swap_moved`` (R,N) bool: some swap moves the agent;
    - ``swap_arrival`` (R,N): for a moved agent, seconds from each of its swaps to its first
      sample within r_d of the new place, before its next swap (the worst over its swaps); NaN
      if it never arrived (or is not moved);
    - ``swap_miss`` (R,N): the closest it came to the new place in that window (m, the worst
      over its swaps); ``swap_t`` (R,N) the time of its last swap (NaN: not moved);
    - ``sse_start`` (R,): where the SSE window starts (s; the flight's start if it is shorter).
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    lead, n = e.shape[:-2], e.shape[-1]
    moved = np.zeros(n, bool)
    arrival = np.full(lead + (n,), np.nan)
    miss = np.full(lead + (n,), np.nan)
    last = np.full(n, np.nan)
    times = {}                                            # agent -> its swap times, in order
    for ts, ag in sorted(((float(s), tuple(a)) for s, a in swaps), key=lambda x: x[0]):
        for a in ag:
            times.setdefault(int(a) - 1, []).append(ts)
    for i, ts_list in times.items():
        moved[i] = True
        last[i] = ts_list[-1]
        worst_delay = np.zeros(lead)
        worst_miss = np.zeros(lead)
        for k, t0 in enumerate(ts_list):
            t1 = ts_list[k + 1] if k + 1 < len(ts_list) else np.inf
            sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
            if not sel.any():                             # the swap comes after the flight's end
                worst_delay = np.full(lead, np.nan)
                worst_miss = np.full(lead, np.nan)
                continue
            first = first_within(t, e[..., i:i + 1], params.r_d, t0, t1)[..., 0]
            worst_delay = np.where(np.isnan(first) | np.isnan(worst_delay), np.nan,
                                   np.maximum(worst_delay, first - t0))
            worst_miss = np.maximum(worst_miss, e[..., sel, i].min(axis=-1))
        arrival[..., i] = worst_delay
        miss[..., i] = worst_miss
    return {
        "formed_time": first_within(t, e, params.r_d),
        "swap_moved": np.broadcast_to(moved, lead + (n,)).copy(),
        "swap_arrival": arrival,
        "swap_miss": miss,
        "swap_t": np.broadcast_to(last, lead + (n,)).copy(),
        "sse_start": np.full(lead, max(float(t[0]), float(t[-1]) - params.sse_window)),
    }


def to_jsonable(summary: dict, params: MetricParams | None = None) -> dict:
    """Lists instead of arrays, NaN -> None (JSON has no NaN)."""
    def conv(v):
        a = np.asarray(v)
        if a.dtype == bool:
            return a.tolist()
        a = a.astype(float)
        return [conv(x) for x in a] if a.ndim else (None if not np.isfinite(a) else float(a))

    out = {k: conv(v) for k, v in summary.items()}
    if params is not None:
        out["params"] = {**asdict(params), "band": params.band}
    return out


def table(summary: dict, run: int = 0) -> str:
    """Human-readable table of one run's metrics."""
    n = len(summary["sse"][run])
    rows = [f"{'agent':>6} {'SSE m':>9} {'MSE m2':>10} {'settle s':>9} {'danger s':>9} "
            f"{'DecPOMDP s':>11} {'longest s':>10} {'activ':>6}"]
    for i in range(n):
        rows.append(f"{i + 1:>6} {summary['sse'][run][i]:9.3f} {summary['mse'][run][i]:10.2f} "
                    f"{summary['settling_time'][run][i]:9.2f} "
                    f"{summary['danger_time_agent'][run][i]:9.2f} "
                    f"{summary['decpomdp_time'][run][i]:11.2f} "
                    f"{summary['decpomdp_longest'][run][i]:10.2f} "
                    f"{int(summary['decpomdp_activations'][run][i]):6d}")
    if "flying_policy" in summary:
        fly = " / ".join(f"{name} " + ", ".join(f"{x:.2f}" for x in summary[f"flying_{name}"][run])
                         for name in ("pid", "policy", "heuristic"))
        rows.append(f"time flying (s): {fly}")
    rows.append(f"MDBA {float(summary['mdba'][run]):.3f} m, collision "
                f"{'yes' if summary['collision'][run] else 'no'}, longest time in danger zone "
                f"{float(summary['danger_time_max'][run]):.2f} s")
    return "\n".join(rows)

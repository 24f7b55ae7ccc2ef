"""The simulator's time loop, compiled: guidance steps ``k0 .. k1 - 1`` of every run at once.

Per guidance step k (t_k = k * guidance_dt), for all B = R * N agents (tools/sim/engine.py
docstring, Fig. 5): the plant's outputs -> sensors (:func:`simplant.sensors.measure_batch`)
-> peer link (:func:`tools.sim.network.deliver` then :func:`~tools.sim.network.view`) ->
:func:`agent.guidance.guidance_row` per agent -> broadcast (:func:`tools.sim.network.send`)
-> the records -> the plant flies the command for guidance_dt / dt RK4 steps (zero-order
hold; the airframe's compiled ``fly``, :func:`simplant.laws.plant_fly`). Every law is the module's own
compiled function; this loop only sequences them, so a flight here computes exactly what
the same calls made one at a time from Python compute (the SITL world and agents do).

A plant without compiled kernels (``model = -1``, the JSBSim airframe) is flown by the
caller: the loop then runs one guidance step and leaves the command in ``plant.U``.

The loop's data are named tuples of arrays (:class:`Plant`, agent/inputs.py's ``Leader``,
:class:`GuidanceBank`, :class:`Recorder`; the sensors' ``Receivers`` and the link's ``Link``),
each updated in place.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agent.guidance import guidance_kernel
from agent.inputs import fill_input
from agent.jit import njit
from simplant.laws import plant_fly, plant_outputs
from simplant.sensors import measure_batch
from simplant.wind import drift_rows, gust_rows

from .network import adsb, deliver, send, traffic_adsb, view
from .radio import radio_on, radio_step

class Plant(NamedTuple):
    """The aircraft of every run: state, parameters, outputs, command, plant grid."""
    model: int            # index of the compiled law in simplant.airframes.LAWS, -1: flown by the caller
    X: np.ndarray         # (B, nx) state
    p: np.ndarray         # the model's parameters (Airframe.params_record)
    y: np.ndarray         # (B, 7) outputs [n, e, d, psi, v, omega, phi]
    U: np.ndarray         # (B, 3) command held [v_cmd, omega_cmd, alt_cmd]
    t: np.ndarray         # (T,) plant times 0 .. duration (T - 1 plant steps)
    dt: float             # plant step
    ratio: int            # plant steps per guidance step
    pos_buf: np.ndarray   # (>= 256 * ratio + 1, B, 3) true positions after each plant step
    # the autopilot's setpoint failsafe (simplant/mavlink_vehicle.py): while an agent is down
    u_last: np.ndarray    # (B, 3) the last setpoint its agent sent (set when it goes down: tools/sim/faults.py)
    sp_age: np.ndarray    # (B,) s since it
    fs: np.ndarray        # (B, 3) CRUISE's hold: speed, course, altitude; fs[:, 1] nan: not engaged
    sp_timeout: float     # s without a setpoint -> CRUISE
    hold_gain: float      # 1/s, CRUISE's heading hold omega = k wrap(psi_hold - psi)
    W: np.ndarray         # (B, 3) the air's velocity at each aircraft this guidance step (simplant/wind.py)
    air: tuple            # simplant.wind.Turbulence: the mean wind and every aircraft's gust filters
    gusty: bool           # turbulence flies (its draws are the chunk's ``air_noise``)


class GuidanceBank(NamedTuple):
    """The batch's guidance (agent/records.py): one configuration, the policy, per-agent
    state and advisory latches, inputs, peer reports (the link's table) and outputs."""
    cfg: np.ndarray       # (1,) CONFIG
    pol: tuple            # agent.records.Policy: the formation policy (the paper's Dec-POMDP)
    enc: tuple            # agent.records.Policy: the encounter policy (agent/safe/encounter.py)
    state: np.ndarray     # (B,) STATE
    pairs: np.ndarray     # (B, M) PAIR
    inp: np.ndarray       # (B,) INPUT
    peers: np.ndarray     # (B, M) PEER
    out: np.ndarray       # (B,) OUTPUT
    gdt: float            # guidance period


class Recorder(NamedTuple):
    """Time-major records: every guidance step (the discrete signals) and every ``every``."""
    z: np.ndarray         # (n_g, B) int8
    s_s: np.ndarray
    e_d: np.ndarray       # float32
    action: np.ndarray
    mode: np.ndarray
    safety: np.ndarray    # (n_g, B) int8: bit 0 the barrier filter changed the command, bit 1 an encounter
    #                       declared, bit 2 the filter's program infeasible (its least-violation fallback acted)
    every: int            # guidance steps per row of rec3 / rec1
    rec3: np.ndarray      # (n_rec, B, 2, 3): pos, pos_hat
    rec1: np.ndarray      # (n_rec, B, 9): psi, psi_hat, v, omega, phi, v_cmd, omega_cmd, alt_cmd, e_psi


@njit(borrowed=True)
def fill_inputs(gd, rx, lead, i0, N, wind):
    """Each agent's :data:`agent.records.INPUT` of plant step ``i0`` (:func:`agent.inputs.fill_input`):
    its receiver's estimate, the leader and its place, and the wind at it (``wind (B, 3)``: what
    ground velocity less airspeed along the heading gives, the agent's air data)."""
    for b in range(gd.inp.shape[0]):
        row = rx.rows[b]
        fill_input(gd.inp[b], gd.peers[b], lead, i0, b % N, lead.t[i0], row.pos_hat, row.vel_hat, row.psi_hat)
        for a in range(3):
            gd.inp[b].wind[a] = wind[b, a]


@njit(borrowed=True)
def record_step(k, rec, gd, rx, y, U):
    """The guidance step's discrete signals, the command into ``U``, every ``rec.every``
    steps the figure channels."""
    out = gd.out
    B = out.shape[0]
    for b in range(B):
        o = out[b]
        rec.z[k, b] = o.z
        rec.s_s[k, b] = o.s_s
        rec.e_d[k, b] = o.e_d
        rec.action[k, b] = o.action
        rec.mode[k, b] = o.mode
        rec.safety[k, b] = (1 if o.filtered else 0) + (2 if o.n_alert > 0 else 0) + (0 if o.feasible else 4)
        U[b, 0], U[b, 1], U[b, 2] = o.v_cmd, o.omega_cmd, o.alt_cmd
    if k % rec.every == 0:
        j = k // rec.every
        for b in range(B):
            o, row = out[b], rx.rows[b]
            for a in range(3):
                rec.rec3[j, b, 0, a] = y[b, a]
                rec.rec3[j, b, 1, a] = row.pos_hat[a]
            rec.rec1[j, b, 0] = y[b, 3]
            rec.rec1[j, b, 1] = row.psi_hat
            rec.rec1[j, b, 2] = y[b, 4]
            rec.rec1[j, b, 3] = y[b, 5]
            rec.rec1[j, b, 4] = y[b, 6]
            rec.rec1[j, b, 5] = o.v_cmd
            rec.rec1[j, b, 6] = o.omega_cmd
            rec.rec1[j, b, 7] = o.alt_cmd
            rec.rec1[j, b, 8] = o.e_psi


@njit(borrowed=True)
def autopilot_rows(k, plant, down, gdt, rec):
    """The command each autopilot flies (simplant/mavlink_vehicle.py): its agent's setpoint;
    with the agent down (a fault), the last one for ``sp_timeout`` s, then CRUISE: the speed of
    the last setpoint, the course and altitude held from that moment. A down agent's guidance is
    not flying (``rec.mode`` -1)."""
    y, U = plant.y, plant.U
    for b in range(U.shape[0]):
        if not down[b]:
            continue
        rec.mode[k, b] = -1
        plant.sp_age[b] += gdt
        for a in range(3):
            U[b, a] = plant.u_last[b, a]
        if plant.sp_age[b] > plant.sp_timeout:
            if np.isnan(plant.fs[b, 1]):
                plant.fs[b, 0], plant.fs[b, 1], plant.fs[b, 2] = plant.u_last[b, 0], y[b, 3], -y[b, 2]
            e = plant.fs[b, 1] - y[b, 3]
            U[b, 0] = plant.fs[b, 0]
            U[b, 1] = plant.hold_gain * math.atan2(math.sin(e), math.cos(e))
            U[b, 2] = plant.fs[b, 2]


@njit
def fly_chunk(k0, k1, plant, n_buf, rx, noise, link, net_u, gd, lead, rec, used, air_noise):
    """Guidance steps ``k0 .. k1 - 1`` (module docstring), every array updated in place.

    ``plant.pos_buf[n_buf:]`` receives the true
    positions after each plant step; ``noise``, ``net_u``: the sensors' and the link's draws
    of the chunk, ``air_noise (samples, R, (N + 1) * 5)`` the turbulence's (one row per gust sample
    in the chunk, simplant/wind.py ``gust_every``); ``used = [sensor calls, loss
    calls]`` of them (set on return).
    Returns ``(n_buf, k)``: ``k = k1`` normally; ``-1 - b`` when row b's method needs a policy
    and none was given; the next step to fly when ``plant.model < 0`` (one step, plant left
    to the caller).
    """
    N = link.peer_index.shape[0]
    ratio, y, X, U = plant.ratio, plant.y, plant.X, plant.U
    nsteps = plant.t.shape[0] - 1
    g0 = -(-k0 // plant.air.every)                    # the chunk's first gust sample
    sc = 0
    nc = 0
    for k in range(k0, k1):
        i0 = k * ratio
        tk = lead.t[i0]
        if plant.model >= 0:
            plant_outputs(plant.model, X, y)
        if plant.gusty and k % plant.air.every == 0:
            gust_rows(plant.air, y[:, 3], air_noise[k // plant.air.every - g0], plant.W)
        sc += measure_batch(tk, y, noise, sc, N, rx, plant.W)
        deliver(k, link)
        view(tk, link)
        fill_inputs(gd, rx, lead, i0, N, plant.W)
        bad = guidance_kernel(gd.cfg, gd.pol, gd.enc, gd.state, gd.pairs, gd.inp, gd.peers, gd.out, gd.gdt)
        if bad >= 0:
            used[0], used[1] = sc, nc
            return n_buf, -1 - bad
        if N >= 2:
            if radio_on(link.ch):                    # the shared channel and the broadcast rates (tools/sim/radio.py)
                radio_step(k, tk, link, gd.inp, gd.out)
            nc += send(k, tk, link, gd.inp, gd.out, y[:, 0:3], net_u, nc)
            adsb(k, tk, link, y, rx.rows)
        traffic_adsb(k, tk, link)
        record_step(k, rec, gd, rx, y, U)
        autopilot_rows(k, plant, link.down, gd.gdt, rec)
        if plant.model < 0:
            used[0], used[1] = sc, nc
            return n_buf, k + 1
        ns = min(ratio, nsteps - i0)
        plant_fly(plant.model, X, U, plant.p, plant.dt, ns, plant.pos_buf[n_buf:n_buf + ns])
        drift_rows(X, plant.W, plant.dt, ns, plant.pos_buf[n_buf:n_buf + ns])
        n_buf += ns
    used[0], used[1] = sc, nc
    return n_buf, k1


@njit
def truth_rows(q, x_bar, ii, jj, e_out, d_out):
    """The true place errors and pair distances of plant steps (the metrics' ``e`` and ``d``):
    ``q (n, R, N, 3)`` true positions, ``x_bar (n, N, 2)`` the places; writes ``e_out (n, R,
    N) = |x_bar - q_NE|`` and ``d_out (n, R, P) = |q_ii - q_jj|`` over the pairs ``ii < jj``."""
    n, R, N = q.shape[0], q.shape[1], q.shape[2]
    for t in range(n):
        for r in range(R):
            for i in range(N):
                e_out[t, r, i] = np.hypot(x_bar[t, i, 0] - q[t, r, i, 0], x_bar[t, i, 1] - q[t, r, i, 1])
            for p in range(ii.size):
                a, b = ii[p], jj[p]
                d0 = q[t, r, a, 0] - q[t, r, b, 0]
                d1 = q[t, r, a, 1] - q[t, r, b, 1]
                d2 = q[t, r, a, 2] - q[t, r, b, 2]
                d_out[t, r, p] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)

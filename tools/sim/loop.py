"""The simulator's time loop, compiled: guidance steps ``k0 .. k1 - 1`` of every run at once.

Per guidance step k (t_k = k * guidance_dt), for all B = R * N agents (tools/sim/engine.py
docstring, Fig. 5): the plant's outputs -> sensors (:func:`simplant.sensors.measure_batch`)
-> peer link (:func:`tools.sim.network.deliver` then :func:`~tools.sim.network.view`) ->
:func:`agent.guidance.guidance_row` per agent -> broadcast (:func:`tools.sim.network.send`)
-> the records -> the plant flies the command for guidance_dt / dt RK4 steps (zero-order
hold; ``simplant.yf22.fly`` / ``simplant.zhang.fly``). Every law is the module's own
compiled function; this loop only sequences them, so a flight here computes exactly what
the same calls made one at a time from Python compute (the SITL world and agents do).

A plant without compiled kernels (``model = -1``, the JSBSim airframe) is flown by the
caller: the loop then runs one guidance step and leaves the command in ``U``.
"""
from __future__ import annotations

from agent.guidance import guidance_row
from agent.jit import njit
from simplant import yf22, zhang
from simplant.sensors import measure_batch

from .network import deliver, send, view

#: compiled plant models, by the index :func:`fly_chunk` takes
MODELS = ("yf22", "zhang")


@njit
def plant_outputs(model, X, y):
    """``y (B, 7)`` = [n, e, d, psi, v, omega, phi] of the model's state X."""
    if model == 0:
        yf22.outputs(X, y)
    elif model == 1:
        zhang.outputs(X, y)


@njit
def plant_fly(model, X, U, p, dt, nsteps, pos_out):
    """``nsteps`` RK4 steps of the model with U held, positions into ``pos_out``."""
    if model == 0:
        yf22.fly(X, U, p, dt, nsteps, pos_out)
    elif model == 1:
        zhang.fly(X, U, p, dt, nsteps, pos_out)


@njit
def fly_chunk(k0, k1, ratio, nsteps, t_plant, dt, gdt, N, model, X, p, y, U, pos_buf, n_buf,
              # sensors
              s_noise, s_use, s_width, sp, sh, sv, s_filt, s_tau, s_rate, s_clock, pos_hat, psi_hat, pos_true,
              # peer network
              lag, q_pos, q_mask, q_t, q_due, peers, net_pos, stamp, valid, r_c, loss, stale_after, net_u, counts,
              # guidance
              cfg, flat, offsets, n_obs, horizon, acc_table, agent, pid_i, pid_e, pid_d, pid_started, ex,
              ex_elapsed, integ, prev_cmd, mux_offset, mode_turn, ref_pos, ref_psi, ref_v, ref_w, f_t,
              d_scratch, out_f, out_i,
              # records
              z_tm, s_tm, ed_tm, act_tm, mode_tm, rec_every, rec3, rec1, used):
    """Guidance steps ``k0 .. k1 - 1`` (module docstring), every array updated in place.

    ``t_plant (T,)``: plant times; ``ref_* (T, ...)``, ``f_t (T, N, 2)``: the reference and
    the formation offsets on the plant grid; ``pos_buf[n_buf:]`` receives the true positions
    after each plant step. ``used = [sensor calls, loss calls]`` of the noise windows
    ``s_noise``, ``net_u`` (set on return); ``counts = [sent, delivered]`` accumulate.
    Returns ``(n_buf, k)``: ``k = k1`` normally; ``-1 - b`` when row b's method needs a policy
    and none was given; the next step to fly when ``model < 0`` (one step, plant left to
    the caller).
    """
    B = X.shape[0]
    R = B // N
    M = peers.shape[1]
    sc = 0
    nc = 0
    for k in range(k0, k1):
        i0 = k * ratio
        tk = t_plant[i0]
        if model >= 0:
            plant_outputs(model, X, y)
        pos, psi = y[:, 0:3], y[:, 3]
        sc += measure_batch(tk, pos, psi, s_noise, sc, N, s_use, s_width, sp, sh, sv, s_filt, s_tau, s_rate,
                            s_clock, pos_hat, psi_hat, pos_true)
        counts[1] += deliver(k, lag, q_pos, q_mask, q_t, q_due, peers, net_pos, stamp)
        view(tk, stamp, stale_after, valid)
        for b in range(B):
            r, i = b // N, b % N
            if not guidance_row(cfg, flat, offsets, n_obs, horizon, acc_table, agent[b], pid_i[b], pid_e[b],
                                pid_d[b], pid_started[b:b + 1], ex[b], ex_elapsed[b:b + 1], integ[b], prev_cmd[b],
                                mux_offset[b], mode_turn[b], pos_hat[b], psi_hat[b], net_pos[r, i], valid[r, i],
                                ref_pos[i0], ref_psi[i0], ref_v[i0], ref_w[i0], f_t[i0, i], gdt, d_scratch[b],
                                out_f[b], out_i[b]):
                used[0], used[1] = sc, nc
                return n_buf, -1 - b
        if N >= 2:
            nc += send(k, lag, tk, pos_hat.reshape(R, N, 3), pos.copy().reshape(R, N, 3), peers, r_c, loss, net_u,
                       nc, q_pos, q_mask, q_t, q_due)
            counts[0] += B * M
        for b in range(B):
            z_tm[k, b] = out_i[b, 0]
            s_tm[k, b] = out_i[b, 1]
            ed_tm[k, b] = out_f[b, 3]
            act_tm[k, b] = out_i[b, 2]
            mode_tm[k, b] = out_i[b, 3]
            U[b, 0], U[b, 1], U[b, 2] = out_f[b, 0], out_f[b, 1], out_f[b, 2]
        if k % rec_every == 0:
            j = k // rec_every
            for b in range(B):
                for a in range(3):
                    rec3[j, b, 0, a] = y[b, a]
                    rec3[j, b, 1, a] = pos_hat[b, a]
                rec1[j, b, 0] = y[b, 3]
                rec1[j, b, 1] = psi_hat[b]
                rec1[j, b, 2] = y[b, 4]
                rec1[j, b, 3] = y[b, 5]
                rec1[j, b, 4] = y[b, 6]
                rec1[j, b, 5] = out_f[b, 0]
                rec1[j, b, 6] = out_f[b, 1]
                rec1[j, b, 7] = out_f[b, 2]
                rec1[j, b, 8] = out_f[b, 4]
        if model < 0:
            used[0], used[1] = sc, nc
            return n_buf, k + 1
        ns = min(ratio, nsteps - i0)
        plant_fly(model, X, U, p, dt, ns, pos_buf[n_buf:n_buf + ns])
        n_buf += ns
    used[0], used[1] = sc, nc
    return n_buf, k1

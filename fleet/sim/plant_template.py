"""Source of the compiled functions that call the generated dispatchers ``vehicle_deriv`` and ``law_kernel``.

Not imported as it stands: :mod:`fleet.sim.dispatch` replaces the marker lines below by a
``vehicle_deriv`` generated from the vehicle registry (one branch per registered type) and a
``law_kernel`` generated from the control-law registry (one branch per law with a kernel), writes
the text into a module in the kernel cache (:mod:`vehicles.codecache`) and imports that. Every
function that calls a dispatcher, directly or not, must live here: numba compiles a callee into
its caller, so a caller cached elsewhere would keep an old dispatcher. Conventions as in
:mod:`fleet.sim.kernels`.
"""

import numba
import numpy as np

from fleet.sim.kernels import (LAW_MATRIX, LINEAR, _csr_matvec, _estimate, _karnopp, _predict, hold_integrals,
                               sense, sensor_shift)

# {vehicle_deriv}: fleet.sim.dispatch puts the generated dispatcher here
# {law_kernel}: fleet.sim.dispatch puts the generated dispatcher here


@numba.njit(cache=True, error_model="numpy", inline="always")
def fleet_deriv(plant, S, ucmd, dS, dt, uapp):
    """dS/dt for the whole fleet with the actuator command ``ucmd`` held (already within the
    actuators' limits, see :func:`plant_advance`); uapp is scratch.

    The linear design model (code :data:`fleet.sim.kernels.LINEAR`) is written out here over global
    offsets rather than dispatched: as a branch of ``vehicle_deriv`` taking the Alin/Blin/x0/u0 arrays
    and their slices it made numba touch the reference counts of the Plant's arrays on every call
    (4x per RK4 step), which cost three quarters of ``plant_advance``. Inlined into ``plant_advance``: as a
    call of its own, each of the four per RK4 step passed the whole Plant record as arguments, half of
    ``plant_advance``'s time (``benchmarks/bench_sim_kernel.py``)."""
    N = plant.code.shape[0]
    n_total = plant.xoff[N]
    ua = S[n_total:]
    dua = dS[n_total:]
    for j in range(ucmd.shape[0]):
        if plant.tau[j] > 0.0:
            dua[j] = (ucmd[j] - ua[j]) / plant.tau[j]
        else:
            dua[j] = 0.0
    for j in range(ucmd.shape[0]):
        uapp[j] = ua[j] if plant.tau[j] > 0.0 else ucmd[j]
    for i in range(N):
        a, b = plant.xoff[i], plant.xoff[i + 1]
        c, d = plant.uoff[i], plant.uoff[i + 1]
        if plant.code[i] == LINEAR:  # x' = A (x - x0) + B (u - u0), the linear design model
            for r in range(b - a):
                s = 0.0
                for q in range(b - a):
                    s += plant.Alin[i, r, q] * (S[a + q] - plant.x0[a + q])
                for q in range(d - c):
                    s += plant.Blin[i, r, q] * (uapp[c + q] - plant.u0[c + q])
                dS[a + r] = s
        else:
            vehicle_deriv(plant.code[i], S[a:b], uapp[c:d], plant.P[i], dS[a:b])
        pos = int(plant.fric[i, 0])
        if pos >= 0:
            vel = int(plant.fric[i, 1])
            _karnopp(S, dS, vel, plant.fric[i, 2], plant.fric[i, 3], plant.fric[i, 4], dt)


@numba.njit(cache=True, error_model="numpy")
def plant_advance(plant, S, ucmd, dt, substeps, work):
    """Integrate the plant over one control period (``substeps`` RK4 steps of ``dt``), in place.

    The truth plant saturates its own inputs: whatever a controller sends, the actuators apply
    ``clip(ucmd, plant.lo, plant.hi)`` (their own limits; +-inf with ``plant.saturation: false``).
    ``work`` is scratch of shape (5, len(S) + len(ucmd)) (see :func:`plant_workspace`).
    """
    n = S.shape[0]
    k1, k2, k3, k4, tmp = work[0, :n], work[1, :n], work[2, :n], work[3, :n], work[4, :n]
    uapp = work[0, n:]
    uact = work[1, n:]
    for j in range(ucmd.shape[0]):
        uact[j] = min(max(ucmd[j], plant.lo[j]), plant.hi[j])
    for _ in range(substeps):
        fleet_deriv(plant, S, uact, k1, dt, uapp)
        for j in range(n):
            tmp[j] = S[j] + 0.5 * dt * k1[j]
        fleet_deriv(plant, tmp, uact, k2, dt, uapp)
        for j in range(n):
            tmp[j] = S[j] + 0.5 * dt * k2[j]
        fleet_deriv(plant, tmp, uact, k3, dt, uapp)
        for j in range(n):
            tmp[j] = S[j] + dt * k3[j]
        fleet_deriv(plant, tmp, uact, k4, dt, uapp)
        for j in range(n):
            S[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@numba.njit(cache=True, error_model="numpy")
def control_step(ctrl, Y, r, xi, Ts, u, z, c, saturated, work):
    """One control tick from measurements Y and reference r (deviation, SI).

    Augmented deviation state xa = [y - x0; xi] (layout of the design), tracking errors
    e = Ce xa + De r (paper eqs 11 and 36), commands c = e + z, inputs
    u = sat(u0 - K xa) (paper eq 14 with the sign convention u = -K x_aug on deviations; sat clamps
    to the controller's limits ``ctrl.lo``/``ctrl.hi``: the narrowest of the limits chain, :mod:`fleet.limits`),
    then the integrators advance xi += Ts e, except for vehicles with a saturated input
    (clamping anti-windup). A vehicle whose law has a kernel (``ctrl.law``, :mod:`fleet.laws`) gets its
    inputs from it before the clamping. Writes z, c, u and xi in place; ``work`` is scratch of length
    3 n_total + 3 N p (see :func:`control_workspace`).

    A vehicle with a filter (``ctrl.est_on``) is fed back its estimate instead: the measured states
    correct the a priori estimate, ``xh[k|k] = xh[k|k-1] + M (y_meas - x0 - xh[k|k-1])``, the law
    runs on ``x0 + xh[k|k]`` in place of Y, and after the clamping the filter predicts
    ``xh[k+1|k] = Ad xh[k|k] + Bd (u - u0)`` with the command sent (:mod:`designs.estimation`).
    """
    nz = ctrl.zidx.shape[0]
    n_x = ctrl.aug_of_x.shape[0]
    xa = work[: n_x + nz]
    e = work[n_x + nz : n_x + 2 * nz]
    er = work[n_x + 2 * nz : n_x + 3 * nz]
    Yh = work[n_x + 3 * nz : 2 * n_x + 3 * nz]  # what the law sees: Y, or the estimate
    tmp = work[2 * n_x + 3 * nz : 3 * n_x + 3 * nz]
    for j in range(n_x):
        Yh[j] = Y[j]
    _estimate(ctrl, Y, Yh, tmp)  # the vehicles with a filter (ctrl.est_on)
    for j in range(n_x):
        xa[ctrl.aug_of_x[j]] = Yh[j] - ctrl.x0[j]
    for k in range(nz):
        xa[ctrl.aug_of_xi[k]] = xi[k]
        z[k] = Yh[ctrl.zidx[k]] - ctrl.x0[ctrl.zidx[k]]
    _csr_matvec(ctrl.ce_ptr, ctrl.ce_idx, ctrl.ce_val, xa, e)
    _csr_matvec(ctrl.de_ptr, ctrl.de_idx, ctrl.de_val, r, er)
    for k in range(nz):
        e[k] += er[k]
        c[k] = e[k] + z[k]
    _csr_matvec(ctrl.k_ptr, ctrl.k_idx, ctrl.k_val, xa, u)
    for j in range(u.shape[0]):
        u[j] = ctrl.u0[j] - u[j]
        for q in range(ctrl.f_ptr[j], ctrl.f_ptr[j + 1]):
            u[j] += ctrl.f_val[q] * c[ctrl.f_idx[q]]
    for i in range(ctrl.law.shape[0]):
        if ctrl.law[i] != LAW_MATRIX:
            law_kernel(ctrl.law[i], ctrl, i, Yh, c, Ts, u)
    for v in range(saturated.shape[0]):
        saturated[v] = False
    for j in range(u.shape[0]):
        uj = u[j]
        if uj > ctrl.hi[j]:
            uj = ctrl.hi[j]
            saturated[ctrl.owner_u[j]] = True
        elif uj < ctrl.lo[j]:
            uj = ctrl.lo[j]
            saturated[ctrl.owner_u[j]] = True
        if ctrl.u_step[j] > 0.0:  # integer commands (limits are whole steps on real servos)
            uj = np.round(uj / ctrl.u_step[j]) * ctrl.u_step[j]
        u[j] = uj
    for k in range(nz):
        if not saturated[ctrl.owner_z[k]]:
            xi[k] += Ts * e[k]
    _predict(ctrl, u, tmp)


@numba.njit(cache=True, error_model="numpy")
def control_tick(ctrl, Y, r, xi, Ts, u, z, c, saturated, work, xi_before):
    """The control step of a tick: :func:`control_step`, with the integral states as they were before
    its update copied to ``xi_before`` (what the logs and the agents' command messages record for the tick)."""
    hold_integrals(xi, xi_before)
    control_step(ctrl, Y, r, xi, Ts, u, z, c, saturated, work)


@numba.njit(cache=True, error_model="numpy")
def simulate_ticks(plant, ctrl, sensor, S, xi, k0, k1, R, noise, Ts, dt, substeps, limit,
                   log_every, log_t, log_r, log_x, log_u, log_z, log_c, log_xi):
    """Run control ticks k0 <= k < k1 (R and noise rows are indexed k - k0), each composed of the
    tick's pieces (:mod:`fleet.sim.tick`): ``sense`` -> ``hold_integrals`` + ``control_step`` (``control_tick``)
    -> log -> ``plant_advance`` -> ``sensor_shift``.

    Logs every ``log_every``-th tick into row k // log_every (truth x, its outputs' deviations z, the
    commands c, the inputs u and the integral states before the tick's update).
    Returns (status, tick): status 0 = ok, 1 = non-finite state, 2 = runaway state
    (|x - x0| > limit); tick is the first bad tick.
    """
    n_total = ctrl.aug_of_x.shape[0]
    m_total = ctrl.u0.shape[0]
    nz = ctrl.zidx.shape[0]
    N = plant.code.shape[0]
    u = np.empty(m_total)
    z = np.empty(nz)
    c = np.empty(nz)
    sat = np.zeros(N, dtype=np.bool_)
    pwork = np.empty((5, S.shape[0] + m_total))  # plant_workspace
    cwork = np.empty(3 * n_total + 3 * nz)  # control_workspace
    xi_before = np.empty(nz)
    for k in range(k0, k1):
        row = k - k0
        delayed = sense(sensor, S, noise[row])
        # control_tick's two steps, called here directly: numba copies the arguments of an inlined function
        # (an incref of every Controller array per tick, kept because the opaque control_step call sits
        # between them and their decrefs), and a call of a non-inlined control_tick does the same on entry
        hold_integrals(xi, xi_before)
        control_step(ctrl, delayed, R[row], xi, Ts, u, z, c, sat, cwork)
        if k % log_every == 0:
            L = k // log_every
            log_t[L] = k * Ts  # element loops: a row slice here would be a reference to count per tick
            for q in range(R.shape[1]):
                log_r[L, q] = R[row, q]
            for j in range(n_total):
                log_x[L, j] = S[j]
            for j in range(m_total):
                log_u[L, j] = u[j]
            for q in range(nz):
                log_z[L, q] = S[ctrl.zidx[q]] - ctrl.x0[ctrl.zidx[q]]
                log_c[L, q] = c[q]
                log_xi[L, q] = xi_before[q]
        plant_advance(plant, S, u, dt, substeps, pwork)
        sensor_shift(sensor)
        for j in range(n_total):
            if not np.isfinite(S[j]):
                return 1, k
            if abs(S[j] - ctrl.x0[j]) > limit:
                return 2, k
    return 0, k1


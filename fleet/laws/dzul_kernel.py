"""The compiled per-tick kernel of the Dzul et al. law (:mod:`fleet.laws.dzul`), called by the controller
kernel's generated law dispatch (:mod:`fleet.sim.dispatch`) with the signature every law kernel has:
``kernel(ctrl, i, Y, c, Ts, u)`` writes vehicle i's inputs into ``u`` (before the clamping) from the
measured or estimated state Y and the commands c, and may update ``ctrl.law_state[i]``.

Kept apart from the law's configuration module so that reading an experiment does not import numba.
"""

import numba

#: the law's parameter columns (Controller.law_par)
DZ_ADAPTIVE, DZ_THETA0, DZ_DELTA, DZ_GAMMA, DZ_C1, DZ_C2, DZ_A1, DZ_A2, DZ_K7, DZ_K8, DZ_K3, DZ_K4, DZ_K5, DZ_K6 = range(14)
PARAMS = 14


@numba.njit(cache=True, error_model="numpy")
def dzul_law(ctrl, i, Y, c, Ts, u):
    """Dzul, Lozano & Castillo section III, for a ``vstand_yaw`` vehicle i (absolute inputs).

    Altitude: ``u1 = theta - a1 z_dot - a2 (z - z_d)`` (pole placement around the hover
    collective theta = k2/k1). Adaptive: ``theta' = -gamma (c1 (z - z_d) + c2 z_dot)`` (gradient
    rule, paper eq 53) projected onto [theta0 - delta, theta0 + delta]; non-adaptive: theta
    stays theta0. Yaw: ``u2 = [(k4 - k7) psi_dot + k5 u1 + k6 - k8 (psi - psi_d)] / k3``
    (eq 17, coupling cancelled with the nominal k3..k6). z - z_d and psi - psi_d are the
    deviations of the outputs from the vehicle's command.
    """
    p = ctrl.law_par[i]
    a = 0
    for j in range(ctrl.owner_u.shape[0]):
        if ctrl.owner_u[j] == i:
            a = j
            break
    zi = 0
    for k in range(ctrl.owner_z.shape[0]):
        if ctrl.owner_z[k] == i:
            zi = k
            break
    x_base = ctrl.zidx[zi]  # global index of the vehicle's first state (altitude)
    z_err = (Y[x_base] - ctrl.x0[x_base]) - c[zi]
    psi_err = (Y[x_base + 1] - ctrl.x0[x_base + 1]) - c[zi + 1]
    z_dot = Y[x_base + 2]
    psi_dot = Y[x_base + 3]
    theta = ctrl.law_state[i]
    u1 = theta - p[DZ_A1] * z_dot - p[DZ_A2] * z_err
    u[a] = u1
    u[a + 1] = ((p[DZ_K4] - p[DZ_K7]) * psi_dot + p[DZ_K5] * u1 + p[DZ_K6] - p[DZ_K8] * psi_err) / p[DZ_K3]
    if p[DZ_ADAPTIVE] != 0.0:
        theta -= Ts * p[DZ_GAMMA] * (p[DZ_C1] * z_err + p[DZ_C2] * z_dot)
        lo, hi = p[DZ_THETA0] - p[DZ_DELTA], p[DZ_THETA0] + p[DZ_DELTA]
        ctrl.law_state[i] = min(max(theta, lo), hi)

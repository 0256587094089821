"""Track–soil contact forces and one semi-implicit vehicle step (reference/terramechanics.md).

Each track's contact patch is a grid of elements. An element's shear displacement j is the
integral of its slip velocity since it entered the contact (quasi-steady closed form); its
stress follows Mohr–Coulomb strength and Janosi–Hanamoto build-up,

    τ = (c + p tan φ)(1 − exp(−|j|/K)),

and acts against the element's slip velocity. The force is a steep function of the body and
belt velocities (stiff: a 0.025 ms explicit step is needed on high-cohesion clay), so the
velocity update is linearly implicit Euler with the analytic Jacobian of the forces:

    (I − h A) Δq = h f(q),   q = (u, v, Ω, V_l, V_r),   A = ∂f/∂q,

which is stable at the 1 ms control period on every soil. numba compiles the kernel: a few
hundred elements every millisecond would cost CPython far more than the loop's budget.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Indices into the state vector.
X, Y, THETA, U, V, W, VL, VR, SL, SR = range(10)
STATE_SIZE = 10
# Indices into the parameter vector built by `pack_params`.
(P_MASS, P_INERTIA, P_TAU_MAX, P_K, P_AREA, P_VMIN, P_EPS, P_ROLL, P_ROLL_V,
 P_DRIVE_TAU, P_FORCE_MAX, P_BELT_MASS, P_HALF_L) = range(13)
PARAM_SIZE = 13


@njit(cache=True)
def _contact(q, ex, ey, half_c2, left, prm, f, jac):
    """Sum of element forces F = (F_x, F_y, M_z, F_x,l, F_x,r) and ∂F/∂q into f, jac."""
    u, v, w = q[0], q[1], q[2]
    tau_max, kmod, area, vmin, eps = prm[P_TAU_MAX], prm[P_K], prm[P_AREA], prm[P_VMIN], prm[P_EPS]
    for r in range(5):
        f[r] = 0.0
        for c in range(5):
            jac[r, c] = 0.0
    gvx = np.zeros(5)
    gvy = np.zeros(5)
    gjx = np.zeros(5)
    gjy = np.zeros(5)
    for i in range(ex.shape[0]):
        col = 3 if left[i] else 4
        vt = q[col]
        sgn = 1.0 if vt >= 0.0 else -1.0
        vte = abs(vt)
        dvte = sgn
        if vte < vmin:
            vte = vmin
            dvte = 0.0
        x, y = ex[i], ey[i]
        # Distance since entry: from the front edge while the belt runs backwards under the
        # chassis (driving forward), from the rear edge otherwise.
        d = prm[P_HALF_L] - sgn * x
        vsx = u - w * y - vt
        vsy = v + w * x
        jx = vsx * d / vte
        jy = (v * d + sgn * w * half_c2[i]) / vte
        jm = math.sqrt(jx * jx + jy * jy + 1e-18)
        vm = math.sqrt(vsx * vsx + vsy * vsy + eps * eps)
        ex_j = math.exp(-jm / kmod)
        tau = tau_max * (1.0 - ex_j)
        dtau = tau_max * ex_j / kmod
        s = -tau * area / vm
        fx, fy = s * vsx, s * vsy
        # Partials of slip velocity and shear displacement in q = (u, v, Ω, V_l, V_r).
        for c in range(5):
            gvx[c] = 0.0
            gvy[c] = 0.0
        gvx[0], gvx[2], gvx[col] = 1.0, -y, -1.0
        gvy[1], gvy[2] = 1.0, x
        for c in range(5):
            gjx[c] = gvx[c] * d / vte
            gjy[c] = 0.0
        gjy[1], gjy[2] = d / vte, sgn * half_c2[i] / vte
        gjx[col] -= jx * dvte / vte
        gjy[col] -= jy * dvte / vte
        # dF = −A [τ' ∂|j| v̂ + τ (I − v̂v̂ᵀ)/|v| ∂v]
        ux, uy = vsx / vm, vsy / vm
        for c in range(5):
            dj = (jx * gjx[c] + jy * gjy[c]) / jm
            dvn = ux * gvx[c] + uy * gvy[c]
            dfx = -area * (dtau * dj * ux + tau * (gvx[c] - ux * dvn) / vm)
            dfy = -area * (dtau * dj * uy + tau * (gvy[c] - uy * dvn) / vm)
            jac[0, c] += dfx
            jac[1, c] += dfy
            jac[2, c] += x * dfy - y * dfx
            jac[col, c] += dfx
        f[0] += fx
        f[1] += fy
        f[2] += x * fy - y * fx
        f[col] += fx


@njit(cache=True)
def _solve(a, b):
    """Gaussian elimination with partial pivoting for the small dense implicit system."""
    n = b.shape[0]
    for k in range(n):
        p = k
        for r in range(k + 1, n):
            if abs(a[r, k]) > abs(a[p, k]):
                p = r
        if p != k:
            for c in range(n):
                a[k, c], a[p, c] = a[p, c], a[k, c]
            b[k], b[p] = b[p], b[k]
        for r in range(k + 1, n):
            m = a[r, k] / a[k, k]
            for c in range(k, n):
                a[r, c] -= m * a[k, c]
            b[r] -= m * b[k]
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for c in range(k + 1, n):
            acc -= a[k, c] * b[c]
        b[k] = acc / a[k, k]
    return b


@njit(cache=True)
def step(state, set_left, set_right, dt, ex, ey, half_c2, left, prm, accel):
    """Advance `state` by dt in place; the body-frame specific force goes into `accel`.

    Rigid body: m(u̇ − Ωv) = ΣF_x − R, m(v̇ + Ωu) = ΣF_y, I Ω̇ = ΣM_z. Drives: velocity loops
    with disturbance feed-forward, m_b V̇_t = F_m − F_x,track, |F_m| ≤ F_max.
    """
    q = state[U:SR]
    f = np.zeros(5)
    jac = np.zeros((5, 5))
    _contact(q, ex, ey, half_c2, left, prm, f, jac)
    m, inertia = prm[P_MASS], prm[P_INERTIA]
    u, v, w = q[0], q[1], q[2]
    th = math.tanh(u / prm[P_ROLL_V])
    roll = prm[P_ROLL] * th
    droll = prm[P_ROLL] * (1.0 - th * th) / prm[P_ROLL_V]
    rhs = np.zeros(5)
    a = np.zeros((5, 5))
    rhs[0] = (f[0] - roll) / m + w * v
    rhs[1] = f[1] / m - w * u
    rhs[2] = f[2] / inertia
    for c in range(5):
        a[0, c] = jac[0, c] / m
        a[1, c] = jac[1, c] / m
        a[2, c] = jac[2, c] / inertia
    a[0, 0] -= droll / m
    a[0, 1] += w
    a[0, 2] += v
    a[1, 0] -= w
    a[1, 2] -= u
    tau_d, fmax, mb = prm[P_DRIVE_TAU], prm[P_FORCE_MAX], prm[P_BELT_MASS]
    for k, target in ((3, set_left), (4, set_right)):
        force = mb * (target - q[k]) / tau_d + f[k]
        if abs(force) <= fmax:
            rhs[k] = (target - q[k]) / tau_d
            a[k, k] = -1.0 / tau_d
        else:
            rhs[k] = (math.copysign(fmax, force) - f[k]) / mb
            for c in range(5):
                a[k, c] = -jac[k, c] / mb
    for r in range(5):
        for c in range(5):
            a[r, c] = -dt * a[r, c]
        a[r, r] += 1.0
        rhs[r] *= dt
    dq = _solve(a, rhs)
    for k in range(5):
        state[U + k] += dq[k]
    u, v, w = state[U], state[V], state[W]
    th_mid = state[THETA] + 0.5 * w * dt
    c, s = math.cos(th_mid), math.sin(th_mid)
    state[X] += (u * c - v * s) * dt
    state[Y] += (u * s + v * c) * dt
    state[THETA] += w * dt
    state[SL] += state[VL] * dt
    state[SR] += state[VR] * dt
    accel[0] = (f[0] - roll) / m
    accel[1] = f[1] / m

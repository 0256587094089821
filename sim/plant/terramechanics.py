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

Each element carries its own soil (rows G_TAU, G_K of the geometry: τ_max = c + p tan φ and
K), so a track half on one soil and half on another is simulated as such; on uniform ground
every row holds the one soil's values, the same doubles the kernel used before. On a
scenario's soil regions `lay_soil` writes the rows each step from the soil under each
element's ground position, and the compaction resistance becomes the sum of the elements'
shares, with the yaw moment of a difference between the tracks (P_ROLL_M = Σ y_i r_i).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Indices into the state vector: pose, velocities q = (u, v, Ω, V_l, V_r), belt travel, the
# body-frame specific force; then the contact forces and Jacobian at q (cached for the next
# step), whether that cache is valid, a count of contact evaluations, a count of steps that
# ended at NEWTON_MAX_ITER above NEWTON_TOL, the largest residual a step ended with, and each
# drive's force limit (0 with its power stage off: the belt coasts).
X, Y, THETA, U, V, W, VL, VR, SL, SR, AX, AY = range(12)
F0, J0, CACHE_OK, EVALS, CAPPED, WORST, FMAX_L, FMAX_R = 12, 17, 42, 43, 44, 45, 46, 47
STATE_SIZE = 48
NEWTON_TOL = 1e-5  # m/s, rad/s: backward-Euler residual accepted
NEWTON_MAX_ITER = 12
MAX_SPLIT = 16  # substeps a step that did not converge is done again in, at most
SOLVED_TOL = 1e-14  # m/s, rad/s: a start state this close already is the step's solution
# Rows of the element geometry array: x, y, (L²/4 − x²)/2, 1.0 for the left track, and the
# element's soil: shear strength τ_max [Pa] and shear deformation modulus K [m].
G_X, G_Y, G_HALF_C2, G_LEFT, G_TAU, G_K = range(6)
GEOM_ROWS = 6
# Indices into the parameter vector built by TrackedVehicle._pack; P_ROLL is the total
# compaction resistance [N], P_ROLL_M its yaw moment coefficient Σ y_i r_i [N m] (0 on
# uniform ground).
(P_MASS, P_INERTIA, P_AREA, P_VMIN, P_EPS, P_ROLL, P_ROLL_V,
 P_DRIVE_TAU, P_BELT_MASS, P_HALF_L, P_ROLL_M) = range(11)
PARAM_SIZE = 11
# Columns of the soil table `lay_soil` reads: τ_max [Pa], K [m], compaction resistance of
# one element [N]; row 0 is the scenario's default soil, row r + 1 region r.
S_TAU, S_K, S_ROLL = range(3)


@njit(cache=True)
def _contact(q, geom, prm, f, jac):
    """Sum of element forces F = (F_x, F_y, M_z, F_x,l, F_x,r) and ∂F/∂q into f, jac."""
    u, v, w = q[0], q[1], q[2]
    area, vmin, eps = prm[P_AREA], prm[P_VMIN], prm[P_EPS]
    for r in range(5):
        f[r] = 0.0
        for c in range(5):
            jac[r, c] = 0.0
    gvx = np.zeros(5)
    gvy = np.zeros(5)
    gjx = np.zeros(5)
    gjy = np.zeros(5)
    ex, ey, half_c2, left = geom[G_X], geom[G_Y], geom[G_HALF_C2], geom[G_LEFT]
    taus, kmods = geom[G_TAU], geom[G_K]
    for i in range(ex.shape[0]):
        tau_max, kmod = taus[i], kmods[i]
        col = 3 if left[i] > 0.5 else 4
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
def _dynamics(q, f, jac, set_left, set_right, prm, fmax_l, fmax_r, rhs, a):
    """q̇ and ∂q̇/∂q from the contact forces f and their Jacobian at q.

    Rigid body: m(u̇ − Ωv) = ΣF_x − R, m(v̇ + Ωu) = ΣF_y, I Ω̇ = ΣM_z. Drives: velocity loops
    with disturbance feed-forward, m_b V̇_t = F_m − F_x,track, |F_m| ≤ F_max (per track; 0 is
    a power stage that is off: F_m = 0, the soil alone moves the belt).
    """
    m, inertia = prm[P_MASS], prm[P_INERTIA]
    u, v, w = q[0], q[1], q[2]
    th = math.tanh(u / prm[P_ROLL_V])
    rhs[0] = (f[0] - prm[P_ROLL] * th) / m + w * v
    rhs[1] = f[1] / m - w * u
    if prm[P_ROLL_M] != 0.0:  # the tracks on different soils: their resistances yaw
        rhs[2] = (f[2] + prm[P_ROLL_M] * th) / inertia
    else:
        rhs[2] = f[2] / inertia
    for c in range(5):
        a[0, c] = jac[0, c] / m
        a[1, c] = jac[1, c] / m
        a[2, c] = jac[2, c] / inertia
        a[3, c] = 0.0
        a[4, c] = 0.0
    a[0, 0] -= prm[P_ROLL] * (1.0 - th * th) / prm[P_ROLL_V] / m
    if prm[P_ROLL_M] != 0.0:
        a[2, 0] += prm[P_ROLL_M] * (1.0 - th * th) / prm[P_ROLL_V] / inertia
    a[0, 1] += w
    a[0, 2] += v
    a[1, 0] -= w
    a[1, 2] -= u
    tau_d, mb = prm[P_DRIVE_TAU], prm[P_BELT_MASS]
    for k in (3, 4):
        target, fmax = (set_left, fmax_l) if k == 3 else (set_right, fmax_r)
        force = mb * (target - q[k]) / tau_d + f[k]
        if fmax > 0.0 and abs(force) <= fmax:
            rhs[k] = (target - q[k]) / tau_d
            a[k, k] = -1.0 / tau_d
        else:
            rhs[k] = (math.copysign(fmax, force) - f[k]) / mb
            for c in range(5):
                a[k, c] = -jac[k, c] / mb


@njit(cache=True)
def _residual(q, q0, rhs, dt, g):
    """Backward Euler residual g = q − q0 − h q̇(q); returns max |g|."""
    worst = 0.0
    for k in range(5):
        g[k] = q[k] - q0[k] - dt * rhs[k]
        worst = max(worst, abs(g[k]))
    return worst


@njit(cache=True)
def _substep(state, set_left, set_right, h, geom, prm):
    """One backward-Euler step of h; returns the residual it ended with.

    The first iteration is the linearly implicit Euler step; further ones run only while the
    residual exceeds NEWTON_TOL, with step halving when an iteration neither reduces the
    residual nor reaches the tolerance (the contact saturates: on high-cohesion clay a plain
    linearised step chatters). None runs when the state at the start solves the step to
    rounding (SOLVED_TOL: at rest, or in a steady turn under a constant command). Not when
    the first residual is merely below NEWTON_TOL: that residual is h q̇, the step's whole
    velocity change, and accepting it would hold each drive within τ·NEWTON_TOL/h
    (0.2 mm/s) of its setpoint. The forces at the accepted state are kept in `state` and
    reused by the next step, so a step that converges at once costs one contact evaluation.
    """
    q0 = state[U:SL].copy()
    f = state[F0:F0 + 5]
    jac = state[J0:J0 + 25].reshape((5, 5))
    if state[CACHE_OK] == 0.0:
        _contact(q0, geom, prm, f, jac)
        state[EVALS] += 1.0
        state[CACHE_OK] = 1.0
    fl, fr = state[FMAX_L], state[FMAX_R]
    rhs = np.zeros(5)
    a = np.zeros((5, 5))
    g = np.zeros(5)
    dq = np.zeros(5)
    m_sys = np.zeros((5, 5))
    q = q0.copy()
    qn = np.zeros(5)
    fn = np.zeros(5)
    jn = np.zeros((5, 5))
    _dynamics(q, f, jac, set_left, set_right, prm, fl, fr, rhs, a)
    worst = _residual(q, q0, rhs, h, g)
    iterations = 0
    while (worst > SOLVED_TOL if iterations == 0 else worst >= NEWTON_TOL) \
            and iterations < NEWTON_MAX_ITER:
        iterations += 1
        for r in range(5):
            for c in range(5):
                m_sys[r, c] = -h * a[r, c]
            m_sys[r, r] += 1.0
            dq[r] = -g[r]
        _solve(m_sys, dq)
        lam = 1.0
        for _ in range(6):
            for k in range(5):
                qn[k] = q[k] + lam * dq[k]
            _contact(qn, geom, prm, fn, jn)
            state[EVALS] += 1.0
            _dynamics(qn, fn, jn, set_left, set_right, prm, fl, fr, rhs, a)
            trial = _residual(qn, q0, rhs, h, g)
            if trial < worst or trial < NEWTON_TOL:
                break
            lam *= 0.5
        q[:] = qn
        f[:] = fn
        jac[:, :] = jn
        worst = trial
    state[U:SL] = q
    u, v, w = q[0], q[1], q[2]
    th_mid = state[THETA] + 0.5 * w * h
    c, s = math.cos(th_mid), math.sin(th_mid)
    state[X] += (u * c - v * s) * h
    state[Y] += (u * s + v * c) * h
    state[THETA] += w * h
    state[SL] += q[3] * h
    state[SR] += q[4] * h
    state[AX] = (f[0] - prm[P_ROLL] * math.tanh(u / prm[P_ROLL_V])) / prm[P_MASS]
    state[AY] = f[1] / prm[P_MASS]
    return worst


@njit(cache=True, nogil=True)
def step(state, set_left, set_right, dt, geom, prm):
    """Advance `state` by dt in place (backward Euler on the velocities, Newton iterations).

    A step whose Newton iterations end above NEWTON_TOL is done again from its start as 2,
    4, ... up to MAX_SPLIT substeps (the setpoint held): a spin reversed at once on
    high-cohesion clay is beyond Newton at 1 ms. One that still ends above the tolerance is
    counted (state[CAPPED]), and the largest residual a step ended with is kept
    (state[WORST]): an unconverged step is reported, never hidden. Few arguments on purpose:
    numba's dispatcher costs about 0.3 µs per argument. It releases the GIL (nogil), so a
    daemon thread sharing the process with the simulator runs meanwhile.
    """
    start = state.copy()
    worst = _substep(state, set_left, set_right, dt, geom, prm)
    pieces = 1
    while worst >= NEWTON_TOL and pieces < MAX_SPLIT:
        evals = state[EVALS]
        state[:] = start
        state[EVALS] = evals
        pieces *= 2
        worst = 0.0
        for _ in range(pieces):
            worst = max(worst, _substep(state, set_left, set_right, dt / pieces, geom, prm))
    if worst >= NEWTON_TOL:
        state[CAPPED] += 1.0
    state[WORST] = max(state[WORST], worst)


@njit(cache=True)
def _inside(px, py, verts, start, end):
    """Even–odd ray casting: is (px, py) inside the polygon verts[start:end]?"""
    inside = False
    j = end - 1
    for i in range(start, end):
        xi, yi, xj, yj = verts[i, 0], verts[i, 1], verts[j, 0], verts[j, 1]
        if (yi > py) != (yj > py) and px < (xj - xi) * (py - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside


@njit(cache=True)
def region_at(px, py, verts, offsets):
    """The soil table row under a ground point: 1 + the last region (polygon
    verts[offsets[r]:offsets[r + 1]]) that contains it, later regions lying over earlier
    ones; 0 (the default soil) outside them all."""
    for r in range(offsets.shape[0] - 2, -1, -1):
        if _inside(px, py, verts, offsets[r], offsets[r + 1]):
            return r + 1
    return 0


@njit(cache=True, nogil=True)
def lay_soil(state, geom, prm, verts, offsets, soils, rows):
    """Give each element the soil under its ground position at the current pose.

    Writes its τ_max and K into the geometry rows, the compaction resistance Σ r_i into
    P_ROLL and its yaw moment Σ y_i r_i into P_ROLL_M; `rows` keeps each element's soil
    row, and a change of any invalidates the cached contact forces (they were for other
    soil). Returns the row under the vehicle centre O.
    """
    c, s = math.cos(state[THETA]), math.sin(state[THETA])
    ox, oy = state[X], state[Y]
    ex, ey = geom[G_X], geom[G_Y]
    roll = 0.0
    moment = 0.0
    changed = False
    for i in range(ex.shape[0]):
        r = region_at(ox + c * ex[i] - s * ey[i], oy + s * ex[i] + c * ey[i], verts, offsets)
        if r != rows[i]:
            rows[i] = r
            geom[G_TAU, i] = soils[r, S_TAU]
            geom[G_K, i] = soils[r, S_K]
            changed = True
        roll += soils[r, S_ROLL]
        moment += ey[i] * soils[r, S_ROLL]
    prm[P_ROLL] = roll
    prm[P_ROLL_M] = moment
    if changed:
        state[CACHE_OK] = 0.0
    return region_at(ox, oy, verts, offsets)

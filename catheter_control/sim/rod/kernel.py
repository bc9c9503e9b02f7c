"""Compiled kernel of the Cosserat rod (numba): one integration of the rod from base to tip.

The rod is integrated in the *total* wrench of everything distal of the cut
(rod plus the tendon pieces that end distal of it): ``n_tot(s)``,
``m_tot(s)`` about ``p(s)``. Tendons terminate on the rod, so the total wrench
is continuous along the whole catheter (a termination's point force and
moment are internal to the distal body) and obeys the plain rod equations

    n_tot' = -rho g,        m_tot' = -p' x n_tot,

with ``n_tot(L) = F_tip`` and ``m_tot(L) = M_tip``. The rod's own internal
wrench is what the tendons present at ``s`` leave of it:

    R^T m_tot = K (u - u*) + sum_j tau_j r_j x h_j,
    R^T n_tot = n_rod    + sum_j tau_j h_j,      h_j = (v + u x r_j) / |v + u x r_j|

(body frame, tangent = y axis, ``r_j = [d_x, 0, d_z]`` the tendon's location
in the section), solved for the curvature ``u`` and the stretch ``v =
(1 + e) y`` (Kirchhoff: unshearable; ``e = n_rod.y / K_a``) by a fixed point
that contracts by ~``tau r^2 / K_b`` (a few percent for a catheter). This is
Rucker & Webster's (IEEE T-RO 2011) tendon-loaded rod for routing that is
straight within each section, written so that no jump conditions are needed.

Everything here is plain arrays so that numba compiles it once (cached).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FIXED_POINT_ITERATIONS = 4


@njit(cache=True)
def rotation(phi):
    """``exp([phi]x)``: the rotation by the vector ``phi`` [rad] (Rodrigues), 3x3."""
    angle = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    out = np.eye(3)
    if angle == 0.0:
        return out
    x = phi[0] / angle
    y = phi[1] / angle
    z = phi[2] / angle
    s = math.sin(angle)
    c = 1.0 - math.cos(angle)
    out[0, 0] = 1.0 - c * (y * y + z * z)
    out[0, 1] = -s * z + c * x * y
    out[0, 2] = s * y + c * x * z
    out[1, 0] = s * z + c * x * y
    out[1, 1] = 1.0 - c * (x * x + z * z)
    out[1, 2] = -s * x + c * y * z
    out[2, 0] = -s * y + c * x * z
    out[2, 1] = s * x + c * y * z
    out[2, 2] = 1.0 - c * (x * x + y * y)
    return out


@njit(cache=True)
def _strain(R, n_tot, m_tot, tau, r, active, kb, kt, ka, u, v):
    """Curvature ``u`` and stretch ``v`` (body frame) at a cut; ``u``, ``v`` hold the first guess
    and the result."""
    # body-frame total wrench
    mb0 = R[0, 0] * m_tot[0] + R[1, 0] * m_tot[1] + R[2, 0] * m_tot[2]
    mb1 = R[0, 1] * m_tot[0] + R[1, 1] * m_tot[1] + R[2, 1] * m_tot[2]
    mb2 = R[0, 2] * m_tot[0] + R[1, 2] * m_tot[1] + R[2, 2] * m_tot[2]
    nb1 = R[0, 1] * n_tot[0] + R[1, 1] * n_tot[1] + R[2, 1] * n_tot[2]
    n = tau.shape[0]
    for _ in range(FIXED_POINT_ITERATIONS):
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        f1 = 0.0
        for j in range(n):
            if not active[j] or tau[j] == 0.0:
                continue
            rx = r[j, 0]
            rz = r[j, 1]
            # h = v + u x r, r = (rx, 0, rz)
            h0 = v[0] + u[1] * rz
            h1 = v[1] + u[2] * rx - u[0] * rz
            h2 = v[2] - u[1] * rx
            inv = tau[j] / math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
            h0 *= inv
            h1 *= inv
            h2 *= inv
            # r x (tau h)
            t0 += -rz * h1
            t1 += rz * h0 - rx * h2
            t2 += rx * h1
            f1 += h1
        u[0] = (mb0 - t0) / kb
        u[1] = (mb1 - t1) / kt
        u[2] = (mb2 - t2) / kb
        v[0] = 0.0
        v[1] = 1.0 + (nb1 - f1) / ka
        v[2] = 0.0


@njit(cache=True)
def _derivative(y, tau, r, active, kb, kt, ka, rho, gravity, u, v, dy, n_tendons):
    """State derivative; state ``y = [p(3), R(9, row-major), n_tot(3), m_tot(3), path
    length(n)]``."""
    R = y[3:12].reshape(3, 3)
    n_tot = y[12:15]
    m_tot = y[15:18]
    _strain(R, n_tot, m_tot, tau, r, active, kb, kt, ka, u, v)
    # p' = R v
    for i in range(3):
        dy[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
    # R' = R [u]x
    for i in range(3):
        a0 = R[i, 0]
        a1 = R[i, 1]
        a2 = R[i, 2]
        dy[3 + 3 * i + 0] = a1 * u[2] - a2 * u[1]
        dy[3 + 3 * i + 1] = a2 * u[0] - a0 * u[2]
        dy[3 + 3 * i + 2] = a0 * u[1] - a1 * u[0]
    for i in range(3):
        dy[12 + i] = -rho * gravity[i]
    # m_tot' = -p' x n_tot
    dy[15] = -(dy[1] * n_tot[2] - dy[2] * n_tot[1])
    dy[16] = -(dy[2] * n_tot[0] - dy[0] * n_tot[2])
    dy[17] = -(dy[0] * n_tot[1] - dy[1] * n_tot[0])
    for j in range(n_tendons):
        if active[j]:
            rx = r[j, 0]
            rz = r[j, 1]
            h0 = v[0] + u[1] * rz
            h1 = v[1] + u[2] * rx - u[0] * rz
            h2 = v[2] - u[1] * rx
            dy[18 + j] = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
        else:
            dy[18 + j] = 0.0


@njit(cache=True, inline="always")
def _rk4_step(y, h, tau, r, active, kb, kt, ka, rho, gravity, u, v, k1, k2, k3, k4, tmp, n):
    """One classical Runge-Kutta step of length ``h`` (negative: towards the base), in place on
    ``y``."""
    size = y.shape[0]
    _derivative(y, tau, r, active, kb, kt, ka, rho, gravity, u, v, k1, n)
    for q in range(size):
        tmp[q] = y[q] + 0.5 * h * k1[q]
    _derivative(tmp, tau, r, active, kb, kt, ka, rho, gravity, u, v, k2, n)
    for q in range(size):
        tmp[q] = y[q] + 0.5 * h * k2[q]
    _derivative(tmp, tau, r, active, kb, kt, ka, rho, gravity, u, v, k3, n)
    for q in range(size):
        tmp[q] = y[q] + h * k3[q]
    _derivative(tmp, tau, r, active, kb, kt, ka, rho, gravity, u, v, k4, n)
    for q in range(size):
        y[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])


@njit(cache=True)
def _section_tendons(i, locations, terminations, r, active, n):
    """In place: each tendon's location ``r[j]`` in section ``i``, and whether it runs through it
    (``active[j]``: it terminates in section ``i`` or distal of it)."""
    for j in range(n):
        active[j] = terminations[j] >= i
        r[j, 0] = locations[j, i, 0]
        r[j, 1] = locations[j, i, 1]


@njit(cache=True)
def _record_node(trace, curv, node, y, u, v):
    """In place: the state ``y`` and the strain ``u``, ``v`` at ``node`` in ``trace``, ``curv``."""
    trace[node, :] = y
    curv[node, 0:3] = u
    curv[node, 3:6] = v


@njit(cache=True)
def _sweep(
    y,
    backward,
    tau,
    gravity,
    lengths,
    kb,
    kt,
    ka,
    rho,
    steps,
    locations,
    terminations,
    record,
    trace,
    curv,
    first,
):
    """RK4 over every section, base to tip or (``backward``) tip to base, in place on ``y``.

    Recording fills ``trace``/``curv`` base-to-tip in both directions: at a section boundary the
    proximal section's strain, and in ``first[i]`` section ``i``'s own strain at its proximal node.
    """
    n = tau.shape[0]
    m = lengths.shape[0]
    size = y.shape[0]
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    tmp = np.empty(size)
    u = np.zeros(3)
    v = np.zeros(3)
    v[1] = 1.0
    r = np.zeros((n, 2))
    active = np.zeros(n, dtype=np.bool_)
    node = trace.shape[0] - 1 if (record and backward) else 0
    dn = -1 if backward else 1
    for k in range(m):
        i = m - 1 - k if backward else k
        _section_tendons(i, locations, terminations, r, active, n)
        h = (-lengths[i] if backward else lengths[i]) / steps[i]
        if record:  # the strain where the section starts, on its own side
            _derivative(y, tau, r, active, kb[i], kt[i], ka[i], rho[i], gravity, u, v, tmp, n)
            if backward or i == 0:
                _record_node(trace, curv, node, y, u, v)
            if not backward:
                first[i, 0:3] = u
                first[i, 3:6] = v
        for _ in range(steps[i]):
            _rk4_step(
                y,
                h,
                tau,
                r,
                active,
                kb[i],
                kt[i],
                ka[i],
                rho[i],
                gravity,
                u,
                v,
                k1,
                k2,
                k3,
                k4,
                tmp,
                n,
            )
            node += dn
            if record:  # the strain at the node itself, on the side of this section
                _derivative(y, tau, r, active, kb[i], kt[i], ka[i], rho[i], gravity, u, v, tmp, n)
                _record_node(trace, curv, node, y, u, v)
        if (
            record and backward
        ):  # its proximal node: the next (proximal) section overwrites the node's strain
            first[i, 0:3] = curv[node, 0:3]
            first[i, 3:6] = curv[node, 3:6]


@njit(cache=True)
def integrate(
    m0,
    n0,
    tau,
    gravity,
    lengths,
    kb,
    kt,
    ka,
    rho,
    steps,
    locations,
    terminations,
    record,
    trace,
    curv,
    first,
):
    """Integrate the rod from the base (RK4, ``steps[i]`` equal steps in section ``i``).

    Parameters
    ----------
    m0, n0 : (3,) total moment and force at the base [N m], [N] (world frame).
    tau : (n,) tendon tensions [N].
    gravity : (3,) [m/s^2].
    lengths, kb, kt, ka, rho, steps : (m,) per section: l0, K_b, GJ, K_a, linear density, RK4
    steps.
    locations : (n, m, 2) tendon location ``[d_x, d_z]`` per section [m].
    terminations : (n,) section each tendon ends on.
    record : bool; when True ``trace`` (K, 18 + n) gets the state at every node,
        ``curv`` (K, 6) the curvature ``u`` and stretch ``v`` there (K = 1 + sum(steps); at a
        section boundary, the proximal side's) and ``first`` (m, 6) the same at each section's
        first node on the section's own side (where the strain jumps).

    Returns
    -------
    state : (18 + n,) at the tip: p, R, n_tot, m_tot, tendon path lengths [m].
    """
    y = np.zeros(18 + tau.shape[0])
    y[3] = 1.0
    y[7] = 1.0
    y[11] = 1.0
    y[12:15] = n0
    y[15:18] = m0
    _sweep(
        y,
        False,
        tau,
        gravity,
        lengths,
        kb,
        kt,
        ka,
        rho,
        steps,
        locations,
        terminations,
        record,
        trace,
        curv,
        first,
    )
    return y


@njit(cache=True)
def integrate_from_tip(
    tip_state,
    tau,
    gravity,
    lengths,
    kb,
    kt,
    ka,
    rho,
    steps,
    locations,
    terminations,
    record,
    trace,
    curv,
    first,
):
    """Integrate the rod from the tip to the base (RK4, negative steps): the well-conditioned
    direction.

    Shooting from the base with the base moment as unknown is ill-conditioned for a long stiff
    shaft carrying soft distal sections under tip loads (the distal curvature is the small
    difference of two large moments); from the tip the wrench is known where the rod is soft.

    Parameters
    ----------
    tip_state : (18 + n,) p, R (row-major), n_tot, m_tot at the tip, path lengths (0).
    Others as :func:`integrate`; ``trace``/``curv``/``first`` are filled as :func:`integrate` fills
    them.

    Returns
    -------
    state : (18 + n,) at the base; its path lengths are minus the tendon path lengths.
    """
    y = tip_state.copy()
    _sweep(
        y,
        True,
        tau,
        gravity,
        lengths,
        kb,
        kt,
        ka,
        rho,
        steps,
        locations,
        terminations,
        record,
        trace,
        curv,
        first,
    )
    return y

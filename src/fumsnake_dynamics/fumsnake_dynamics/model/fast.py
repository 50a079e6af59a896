"""Compiled equations of motion (numba): the same M, H, G, F as :mod:`.reference`, fast.

Formulation (equivalent to Gibbs-Appell, see docs/dynamics.md): spatial vectors in world
coordinates at the world origin. Joint ``j``'s motion axis is ``s_j = [z_j; o_j x z_j]``
(revolute about axis ``z_j`` through ``o_j``) or ``[0; z_j]`` (prismatic); the velocity of the
frame after joint ``j`` is ``V_j = V_{j-1} + s_j q'_j`` and its velocity-product acceleration
``A_j = A_{j-1} + (V_{j-1} x s_j) q'_j``. Each link's Newton-Euler wrench
``f = I A + V x* (I V)`` is ``d S_i / d(link acceleration)`` of Eq. 8, and
``dS/dq''_j = s_j . (sum of the wrenches outboard of j)`` (the recursive Newton-Euler
projection) gives ``H``; the same projection of minus the gravity and ground wrenches gives ``G``
and ``F``. ``M_ij = s_i . (I^c_j s_j)`` with ``I^c_j`` the composite inertia outboard of joint
``j`` (composite rigid bodies), which is ``d^2 S / dq''_i dq''_j``.

Every function works on preallocated arrays (no allocation per call) and is compiled with
``cache=True``: the machine code is written next to this module (``__pycache__``) or, when that
folder is read-only, to numba's user cache folder (or ``NUMBA_CACHE_DIR``), so a process after
the first one starts without compiling.
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

# par layout (one float array, see pack_parameters)
P_LENGTH, P_MASS, P_IXX, P_IYY, P_IZZ = 0, 1, 2, 3, 4
P_K, P_D, P_CT, P_CN, P_G, P_CONTACT, P_CLAMP = 5, 6, 7, 8, 9, 10, 11
P_MUT, P_MUN, P_EPS = 12, 13, 14
N_PAR = 15


def pack_parameters(model) -> np.ndarray:
    """The model's scalars in the layout the compiled functions read."""
    ground = model.ground
    inertia = model.inertia_cg
    par = np.zeros(N_PAR)
    par[P_LENGTH] = model.length_m
    par[P_MASS] = model.mass_kg
    par[P_IXX], par[P_IYY], par[P_IZZ] = inertia
    par[P_K] = ground.stiffness_n_m
    par[P_D] = ground.damping_n_s_m
    par[P_CT], par[P_CN] = ground.viscous        # zero unless the law includes them
    par[P_MUT], par[P_MUN] = ground.coulomb
    par[P_EPS] = ground.coulomb_regularisation_m_s
    par[P_G] = ground.gravity_m_s2
    par[P_CONTACT] = 1.0 if ground.enabled else 0.0
    par[P_CLAMP] = 1.0 if ground.clamp_normal else 0.0
    return par


@njit(cache=True)
def frames(dh, prism, q, rot, pos, base):
    """World rotation ``rot[i]`` and origin ``pos[i]`` of every DH frame (Eqs. 1-2).

    ``base`` is the VSOP chart: a constant rotation inserted between the VSOP's prismatic and
    revolute joints (identity = the paper's VSOP; see :mod:`.chart`).
    """
    nd = prism.shape[0]
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    for i in range(dh.shape[0]):
        if i == 3:  # after the three slides: apply the chart rotation (world frame, left)
            n00 = base[0, 0] * r00 + base[0, 1] * r10 + base[0, 2] * r20
            n01 = base[0, 0] * r01 + base[0, 1] * r11 + base[0, 2] * r21
            n02 = base[0, 0] * r02 + base[0, 1] * r12 + base[0, 2] * r22
            n10 = base[1, 0] * r00 + base[1, 1] * r10 + base[1, 2] * r20
            n11 = base[1, 0] * r01 + base[1, 1] * r11 + base[1, 2] * r21
            n12 = base[1, 0] * r02 + base[1, 1] * r12 + base[1, 2] * r22
            n20 = base[2, 0] * r00 + base[2, 1] * r10 + base[2, 2] * r20
            n21 = base[2, 0] * r01 + base[2, 1] * r11 + base[2, 2] * r21
            n22 = base[2, 0] * r02 + base[2, 1] * r12 + base[2, 2] * r22
            r00, r01, r02 = n00, n01, n02
            r10, r11, r12 = n10, n11, n12
            r20, r21, r22 = n20, n21, n22
        a = dh[i, 0]
        ca = dh[i, 1]
        sa = dh[i, 2]
        d = dh[i, 3]
        th = dh[i, 4]
        if i < nd:
            if prism[i] != 0:
                d += q[i]
            else:
                th += q[i]
        ct = math.cos(th)
        st = math.sin(th)
        # local origin (a, -sa d, ca d) in the previous frame
        ly = -sa * d
        lz = ca * d
        px += r00 * a + r01 * ly + r02 * lz
        py += r10 * a + r11 * ly + r12 * lz
        pz += r20 * a + r21 * ly + r22 * lz
        # local rotation [[ct, -st, 0], [st ca, ct ca, -sa], [st sa, ct sa, ca]]
        l10 = st * ca
        l11 = ct * ca
        l20 = st * sa
        l21 = ct * sa
        n00 = r00 * ct + r01 * l10 + r02 * l20
        n01 = -r00 * st + r01 * l11 + r02 * l21
        n02 = -r01 * sa + r02 * ca
        n10 = r10 * ct + r11 * l10 + r12 * l20
        n11 = -r10 * st + r11 * l11 + r12 * l21
        n12 = -r11 * sa + r12 * ca
        n20 = r20 * ct + r21 * l10 + r22 * l20
        n21 = -r20 * st + r21 * l11 + r22 * l21
        n22 = -r21 * sa + r22 * ca
        r00, r01, r02 = n00, n01, n02
        r10, r11, r12 = n10, n11, n12
        r20, r21, r22 = n20, n21, n22
        rot[i, 0, 0] = r00
        rot[i, 0, 1] = r01
        rot[i, 0, 2] = r02
        rot[i, 1, 0] = r10
        rot[i, 1, 1] = r11
        rot[i, 1, 2] = r12
        rot[i, 2, 0] = r20
        rot[i, 2, 1] = r21
        rot[i, 2, 2] = r22
        pos[i, 0] = px
        pos[i, 1] = py
        pos[i, 2] = pz


@njit(cache=True)
def evaluate(dh, prism, link_frames, par, base, q, qd, mass, h_out, g_out, f_out, contact,
             rot, pos, axes, vel, acc, fvec):
    """Fill M (``mass``), H, G, F and the ground force on each CG (``contact``) at (q, q')."""
    nd = prism.shape[0]
    frames(dh, prism, q, rot, pos, base)
    # outward pass: joint axes, frame velocities and velocity-product accelerations
    w0 = w1 = w2 = v0 = v1 = v2 = 0.0
    b0 = b1 = b2 = c0 = c1 = c2 = 0.0
    for j in range(nd):
        z0 = rot[j, 0, 2]
        z1 = rot[j, 1, 2]
        z2 = rot[j, 2, 2]
        if prism[j] != 0:
            u0 = u1 = u2 = 0.0
            s3, s4, s5 = z0, z1, z2
        else:
            o0 = pos[j, 0]
            o1 = pos[j, 1]
            o2 = pos[j, 2]
            u0, u1, u2 = z0, z1, z2
            s3 = o1 * z2 - o2 * z1
            s4 = o2 * z0 - o0 * z2
            s5 = o0 * z1 - o1 * z0
        axes[j, 0] = u0
        axes[j, 1] = u1
        axes[j, 2] = u2
        axes[j, 3] = s3
        axes[j, 4] = s4
        axes[j, 5] = s5
        qdj = qd[j]
        # (V x s) q' with V = [w; v], s = [u; s3..5]: [w x u; w x s + v x u]
        b0 += (w1 * u2 - w2 * u1) * qdj
        b1 += (w2 * u0 - w0 * u2) * qdj
        b2 += (w0 * u1 - w1 * u0) * qdj
        c0 += (w1 * s5 - w2 * s4 + v1 * u2 - v2 * u1) * qdj
        c1 += (w2 * s3 - w0 * s5 + v2 * u0 - v0 * u2) * qdj
        c2 += (w0 * s4 - w1 * s3 + v0 * u1 - v1 * u0) * qdj
        w0 += u0 * qdj
        w1 += u1 * qdj
        w2 += u2 * qdj
        v0 += s3 * qdj
        v1 += s4 * qdj
        v2 += s5 * qdj
        vel[j, 0] = w0
        vel[j, 1] = w1
        vel[j, 2] = w2
        vel[j, 3] = v0
        vel[j, 4] = v1
        vel[j, 5] = v2
        acc[j, 0] = b0
        acc[j, 1] = b1
        acc[j, 2] = b2
        acc[j, 3] = c0
        acc[j, 4] = c1
        acc[j, 5] = c2
    half = 0.5 * par[P_LENGTH]
    m = par[P_MASS]
    ixx = par[P_IXX]
    iyy = par[P_IYY]
    izz = par[P_IZZ]
    gm = par[P_G] * m
    use_contact = par[P_CONTACT] != 0.0
    clamp = par[P_CLAMP] != 0.0
    k_spring = par[P_K]
    d_damp = par[P_D]
    c_t = par[P_CT]
    c_n = par[P_CN]
    mu_t = par[P_MUT]
    mu_n = par[P_MUN]
    eps2 = par[P_EPS] * par[P_EPS]
    coulomb = mu_t != 0.0 or mu_n != 0.0
    # inward pass: accumulated wrenches and composite inertia outboard of joint j
    fh0 = fh1 = fh2 = fh3 = fh4 = fh5 = 0.0
    fg0 = fg1 = fg5 = 0.0
    ff0 = ff1 = ff2 = ff3 = ff4 = ff5 = 0.0
    cm = 0.0
    ch0 = ch1 = ch2 = 0.0
    jxx = jyy = jzz = jxy = jxz = jyz = 0.0
    kb = link_frames.shape[0] - 1
    for j in range(nd - 1, -1, -1):
        if kb >= 0 and link_frames[kb] == j:
            ex = rot[j, 0, 0]
            ey = rot[j, 1, 0]
            ez = rot[j, 2, 0]
            yx = rot[j, 0, 1]
            yy = rot[j, 1, 1]
            yz = rot[j, 2, 1]
            zx = rot[j, 0, 2]
            zy = rot[j, 1, 2]
            zz = rot[j, 2, 2]
            cx = pos[j, 0] + half * ex
            cy = pos[j, 1] + half * ey
            cz = pos[j, 2] + half * ez
            # rotational inertia about the CG, world frame: R diag(I) R^T
            ixx_w = ixx * ex * ex + iyy * yx * yx + izz * zx * zx
            iyy_w = ixx * ey * ey + iyy * yy * yy + izz * zy * zy
            izz_w = ixx * ez * ez + iyy * yz * yz + izz * zz * zz
            ixy_w = ixx * ex * ey + iyy * yx * yy + izz * zx * zy
            ixz_w = ixx * ex * ez + iyy * yx * yz + izz * zx * zz
            iyz_w = ixx * ey * ez + iyy * yy * yz + izz * zy * zz
            w0 = vel[j, 0]
            w1 = vel[j, 1]
            w2 = vel[j, 2]
            vo0 = vel[j, 3]
            vo1 = vel[j, 4]
            vo2 = vel[j, 5]
            al0 = acc[j, 0]
            al1 = acc[j, 1]
            al2 = acc[j, 2]
            ao0 = acc[j, 3]
            ao1 = acc[j, 4]
            ao2 = acc[j, 5]
            # CG velocity, momentum about the origin
            vc0 = vo0 + w1 * cz - w2 * cy
            vc1 = vo1 + w2 * cx - w0 * cz
            vc2 = vo2 + w0 * cy - w1 * cx
            p0 = m * vc0
            p1 = m * vc1
            p2 = m * vc2
            l0 = ixx_w * w0 + ixy_w * w1 + ixz_w * w2 + cy * p2 - cz * p1
            l1 = ixy_w * w0 + iyy_w * w1 + iyz_w * w2 + cz * p0 - cx * p2
            l2 = ixz_w * w0 + iyz_w * w1 + izz_w * w2 + cx * p1 - cy * p0
            # I A
            f0 = m * (ao0 + al1 * cz - al2 * cy)
            f1 = m * (ao1 + al2 * cx - al0 * cz)
            f2 = m * (ao2 + al0 * cy - al1 * cx)
            n0 = ixx_w * al0 + ixy_w * al1 + ixz_w * al2 + cy * f2 - cz * f1
            n1 = ixy_w * al0 + iyy_w * al1 + iyz_w * al2 + cz * f0 - cx * f2
            n2 = ixz_w * al0 + iyz_w * al1 + izz_w * al2 + cx * f1 - cy * f0
            # + V x* (I V) = [w x L + v x p; w x p]
            fh0 += n0 + w1 * l2 - w2 * l1 + vo1 * p2 - vo2 * p1
            fh1 += n1 + w2 * l0 - w0 * l2 + vo2 * p0 - vo0 * p2
            fh2 += n2 + w0 * l1 - w1 * l0 + vo0 * p1 - vo1 * p0
            fh3 += f0 + w1 * p2 - w2 * p1
            fh4 += f1 + w2 * p0 - w0 * p2
            fh5 += f2 + w0 * p1 - w1 * p0
            # minus the gravity wrench [c x m g; m g], g = (0, 0, -g)
            fg0 += gm * cy
            fg1 -= gm * cx
            fg5 += gm
            # ground (Eqs. 5-6) at the CG
            fx = fy = fz = 0.0
            if use_contact and cz < 0.0:
                nf = -k_spring * cz - d_damp * vc2
                if clamp and nf < 0.0:
                    nf = 0.0
                et = ex * vc0 + ey * vc1
                vt0 = ex * et
                vt1 = ey * et
                ft = c_t
                fn = c_n
                if coulomb:  # regularised Coulomb: mu / sqrt(|v|^2 + eps^2) on the same split
                    inv = 1.0 / math.sqrt(vc0 * vc0 + vc1 * vc1 + eps2)
                    ft += mu_t * inv
                    fn += mu_n * inv
                fx = -nf * (ft * vt0 + fn * (vc0 - vt0))
                fy = -nf * (ft * vt1 + fn * (vc1 - vt1))
                fz = nf
                ff0 -= cy * fz - cz * fy
                ff1 -= cz * fx - cx * fz
                ff2 -= cx * fy - cy * fx
                ff3 -= fx
                ff4 -= fy
                ff5 -= fz
            contact[kb, 0] = fx
            contact[kb, 1] = fy
            contact[kb, 2] = fz
            # composite inertia: mass, first moment, rotational inertia about the origin
            cm += m
            ch0 += m * cx
            ch1 += m * cy
            ch2 += m * cz
            cc = cx * cx + cy * cy + cz * cz
            jxx += ixx_w + m * (cc - cx * cx)
            jyy += iyy_w + m * (cc - cy * cy)
            jzz += izz_w + m * (cc - cz * cz)
            jxy += ixy_w - m * cx * cy
            jxz += ixz_w - m * cx * cz
            jyz += iyz_w - m * cy * cz
            kb -= 1
        u0 = axes[j, 0]
        u1 = axes[j, 1]
        u2 = axes[j, 2]
        s3 = axes[j, 3]
        s4 = axes[j, 4]
        s5 = axes[j, 5]
        h_out[j] = u0 * fh0 + u1 * fh1 + u2 * fh2 + s3 * fh3 + s4 * fh4 + s5 * fh5
        g_out[j] = u0 * fg0 + u1 * fg1 + s5 * fg5
        f_out[j] = u0 * ff0 + u1 * ff1 + u2 * ff2 + s3 * ff3 + s4 * ff4 + s5 * ff5
        # I^c s = [J u + h x w; m w - h x u]
        fn0 = jxx * u0 + jxy * u1 + jxz * u2 + ch1 * s5 - ch2 * s4
        fn1 = jxy * u0 + jyy * u1 + jyz * u2 + ch2 * s3 - ch0 * s5
        fn2 = jxz * u0 + jyz * u1 + jzz * u2 + ch0 * s4 - ch1 * s3
        fl0 = cm * s3 - (ch1 * u2 - ch2 * u1)
        fl1 = cm * s4 - (ch2 * u0 - ch0 * u2)
        fl2 = cm * s5 - (ch0 * u1 - ch1 * u0)
        fvec[j, 0] = fn0
        fvec[j, 1] = fn1
        fvec[j, 2] = fn2
        fvec[j, 3] = fl0
        fvec[j, 4] = fl1
        fvec[j, 5] = fl2
        for i in range(j + 1):
            mij = (axes[i, 0] * fn0 + axes[i, 1] * fn1 + axes[i, 2] * fn2
                   + axes[i, 3] * fl0 + axes[i, 4] * fl1 + axes[i, 5] * fl2)
            mass[i, j] = mij
            mass[j, i] = mij


@njit(cache=True)
def solve_mixed(mass, h, g, f, qdd_joints, qdd_vsop, tau, chol):
    """Eqs. 17-19: VSOP accelerations from the 6x6 block, then the joint torques.

    The block is Jacobi-scaled (unit diagonal) and Cholesky-factorised; the smallest pivot of
    the scaled factorisation is returned and nothing is solved when it is not positive. Callers
    compare it to a tolerance (a small pivot means an ill-conditioned block).
    """
    nd = mass.shape[0]
    na = nd - 6
    # right-hand side -(uN q''_joints + uH + uG + uF)
    rhs = np.empty(6)
    scale = np.empty(6)
    for i in range(6):
        acc_i = h[i] + g[i] + f[i]
        for j in range(na):
            acc_i += mass[i, 6 + j] * qdd_joints[j]
        rhs[i] = -acc_i
        d = mass[i, i]
        if not d > 0.0:
            return -1.0
        scale[i] = 1.0 / math.sqrt(d)
    min_pivot = 1.0e300
    for j in range(6):
        s = mass[j, j] * scale[j] * scale[j]
        for k in range(j):
            s -= chol[j, k] * chol[j, k]
        if not s > 0.0:
            return s
        if s < min_pivot:
            min_pivot = s
        ljj = math.sqrt(s)
        chol[j, j] = ljj
        for i in range(j + 1, 6):
            s2 = mass[i, j] * scale[i] * scale[j]
            for k in range(j):
                s2 -= chol[i, k] * chol[j, k]
            chol[i, j] = s2 / ljj
    # solve (D^-1/2 M D^-1/2) y = D^-1/2 rhs, x = D^-1/2 y
    y = np.empty(6)
    for i in range(6):
        s = rhs[i] * scale[i]
        for k in range(i):
            s -= chol[i, k] * y[k]
        y[i] = s / chol[i, i]
    for i in range(5, -1, -1):
        s = y[i]
        for k in range(i + 1, 6):
            s -= chol[k, i] * y[k]
        y[i] = s / chol[i, i]
    for i in range(6):
        qdd_vsop[i] = y[i] * scale[i]
    # Eq. 19 (the printed dM q''VSOP + dN q''VSOP reads dM q''VSOP + dN q''joints)
    for j in range(na):
        r = 6 + j
        s = h[r] + g[r] + f[r]
        for i in range(6):
            s += mass[r, i] * qdd_vsop[i]
        for i in range(na):
            s += mass[r, 6 + i] * qdd_joints[i]
        tau[j] = s
    return min_pivot


@njit(cache=True)
def _stage(dh, prism, lf, par, base, y, qa, qda, qdda, q, qd, mass, h, g, f, contact, rot,
           pos, axes, vel, acc, fvec, qdd_vsop, tau, chol):
    na = qa.shape[0]
    for i in range(6):
        q[i] = y[i]
        qd[i] = y[6 + i]
    for i in range(na):
        q[6 + i] = qa[i]
        qd[6 + i] = qda[i]
    evaluate(dh, prism, lf, par, base, q, qd, mass, h, g, f, contact, rot, pos, axes, vel, acc,
             fvec)
    return solve_mixed(mass, h, g, f, qdda, qdd_vsop, tau, chol)


@njit(cache=True, nogil=True)
def rk4_run(dh, prism, lf, par, base, y0, qa, qda, qdda, dt, pivot_tol, rechart_roll, out_y,
            out_tau, out_contact, q, qd, mass, h, g, f, contact, rot, pos, axes, vel, acc, fvec,
            chol):
    """Classical RK4 on the VSOP state ``y = (q_vsop, q'_vsop)`` with prescribed joints.

    ``qa, qda, qdda`` hold the joints at the half-step grid ``t0 + i dt / 2`` (``2 K + 1``
    rows for ``K`` steps). Row ``k`` of the outputs is the state, the joint torques (Eq. 19) and
    the ground forces at ``t0 + k dt``.

    Returns:
        ``(kind, k, pivot)``: kind 0 = done (``pivot`` the smallest seen), 1 = the VSOP block
        failed at step ``k`` (pivot below ``pivot_tol``, or a non-finite state), 2 = row ``k``
        is written and its roll exceeds ``rechart_roll``: change chart and continue from ``k``.
    """
    n_steps = out_y.shape[0] - 1
    y = y0.copy()
    yt = np.empty(12)
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    qdd_vsop = np.empty(6)
    tau = np.empty(qa.shape[1])
    worst = 1.0e300
    for k in range(n_steps + 1):
        row = 2 * k
        piv = _stage(dh, prism, lf, par, base, y, qa[row], qda[row], qdda[row], q, qd, mass, h,
                     g, f, contact, rot, pos, axes, vel, acc, fvec, qdd_vsop, tau, chol)
        if not piv >= pivot_tol:
            return 1, k, piv
        worst = min(worst, piv)
        for i in range(12):
            out_y[k, i] = y[i]
        for i in range(tau.shape[0]):
            out_tau[k, i] = tau[i]
        for i in range(contact.shape[0]):
            out_contact[k, i, 0] = contact[i, 0]
            out_contact[k, i, 1] = contact[i, 1]
            out_contact[k, i, 2] = contact[i, 2]
        if k == n_steps:
            break
        if abs(y[4]) > rechart_roll:
            return 2, k, worst
        for i in range(6):
            k1[i] = y[6 + i]
            k1[6 + i] = qdd_vsop[i]
            yt[i] = y[i] + 0.5 * dt * k1[i]
            yt[6 + i] = y[6 + i] + 0.5 * dt * k1[6 + i]
        piv = _stage(dh, prism, lf, par, base, yt, qa[row + 1], qda[row + 1], qdda[row + 1], q,
                     qd, mass, h, g, f, contact, rot, pos, axes, vel, acc, fvec, qdd_vsop, tau,
                     chol)
        if not piv >= pivot_tol:
            return 1, k, piv
        for i in range(6):
            k2[i] = yt[6 + i]
            k2[6 + i] = qdd_vsop[i]
            yt[i] = y[i] + 0.5 * dt * k2[i]
            yt[6 + i] = y[6 + i] + 0.5 * dt * k2[6 + i]
        piv = _stage(dh, prism, lf, par, base, yt, qa[row + 1], qda[row + 1], qdda[row + 1], q,
                     qd, mass, h, g, f, contact, rot, pos, axes, vel, acc, fvec, qdd_vsop, tau,
                     chol)
        if not piv >= pivot_tol:
            return 1, k, piv
        for i in range(6):
            k3[i] = yt[6 + i]
            k3[6 + i] = qdd_vsop[i]
            yt[i] = y[i] + dt * k3[i]
            yt[6 + i] = y[6 + i] + dt * k3[6 + i]
        piv = _stage(dh, prism, lf, par, base, yt, qa[row + 2], qda[row + 2], qdda[row + 2], q,
                     qd, mass, h, g, f, contact, rot, pos, axes, vel, acc, fvec, qdd_vsop, tau,
                     chol)
        if not piv >= pivot_tol:
            return 1, k, piv
        for i in range(6):
            k4[i] = yt[6 + i]
            k4[6 + i] = qdd_vsop[i]
        finite = True
        for i in range(12):
            y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if not math.isfinite(y[i]):
                finite = False
        if not finite:
            return 1, k + 1, math.nan
    return 0, -1, worst


@njit(cache=True, nogil=True)
def quintic_samples(t0, dt, n_sub, q0, v0, a0, q1, v1, a1, qa, qda, qdda):
    """The quintic of :class:`~.trajectory.QuinticSegment` from ``(q0, v0, a0)`` at ``t0`` to
    ``(q1, v1, a1)`` at ``t0 + dt``, sampled on the RK4 half-step grid of ``n_sub`` substeps
    (``2 n_sub + 1`` rows, :func:`~.trajectory.half_step_times`) into ``qa, qda, qdda``: the
    same arithmetic in the same order as the numpy version (the two agree to the last bit)."""
    h = (t0 + dt) - t0
    hs = 0.5 * (dt / n_sub)
    for j in range(q0.shape[0]):
        c0 = q0[j]
        c1 = v0[j] * h
        c2 = 0.5 * a0[j] * h * h
        dq = q1[j] - q0[j] - v0[j] * h - 0.5 * a0[j] * h * h
        dv = (v1[j] - v0[j] - a0[j] * h) * h
        da = (a1[j] - a0[j]) * h * h
        c3 = 10.0 * dq - 4.0 * dv + 0.5 * da
        c4 = -15.0 * dq + 7.0 * dv - da
        c5 = 6.0 * dq - 3.0 * dv + 0.5 * da
        for i in range(2 * n_sub + 1):
            s = ((t0 + hs * i) - t0) / h
            qa[i, j] = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
            qda[i, j] = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
            qdda[i, j] = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (h * h)

#!/usr/bin/env python3
"""The time-optimal control parameterization solved by scipy's SLSQP, against `controller trajopt`.

The problem (controller/design/src/timeopt/param.rs): minimize t_f over the inputs u_k, piecewise
constant on N equal intervals of t_f / N with |u_i| <= b_i, and t_f, subject to the RK4 map
(S classical fixed-step RK4 sub-steps per interval, h = t_f / (N S)) taking x0 to x_f exactly.
The variables are the scaled inputs u_i / b_i in [-1, 1] (interval-major: p[2 k + i]) and t_f.

This port has, like the Rust code:
- the IBM 7535 two-link arm (plant-sim/model/src/arm.rs, horizontal: no gravity) with the same
  operation order, so that the RK4 map agrees with Rust's to rounding (bit for bit in practice);
  with the (A6) friction preset, viscous friction and the Coulomb stick-slip treatment of
  plant-sim/model/src/friction.rs (stick band DV, decay TAU, creep level V_CREEP);
- exact forward sensitivities of the RK4 map (controller/design/src/timeopt/sens.rs): the
  derivative of one RK4 step with respect to the state, the held input and the step length, from
  the analytic Jacobians df/dx, df/du at the four stage states, propagated through the steps as the
  4 x (2 N + 1) sensitivity matrix. Inside a joint's stick band the Rust code differences f
  numerically (one-sidedly across the Coulomb jump); here the stick/slip mode f selects there is
  differentiated analytically instead, which is what those differences approximate. Velocity
  reversals under Coulomb friction get the same saltation matrices as in Rust.

Vectorization: the states must be stepped one after the other (each step needs the last), so one
Python loop over the RK4 steps computes the states in scalar arithmetic (a 2 x 2 closed form; the
same operations as Rust). Everything else is numpy over all steps at once: the Jacobians at all
4 N S stage states, the step derivatives (batched 4 x 4 products), and the sensitivity matrix,
whose update per step is one (4 x 4) @ (4 x P) product and two column additions.

Timing: scipy.optimize.minimize(method='SLSQP') from the default guess of param::default_guess,
with exact gradients of the objective and of the terminal equality constraints; a callback records
when an iterate first is feasible (|x(t_f) - x_f| <= 1e-6) with t_f within 0.1 % of Rust's best
(or below it). The Rust side runs R times each (median of its `seconds`):
- from the same start: `trajopt --init` with that guess (one SQP run, best.rs `solve_from`), the
  ratio "same start" (SLSQP's time to 0.1 % over Rust's time, where Rust's run also ends within
  0.1 % of the best);
- the whole default strategy (best.rs `solve_best`, every start included): the ratio "strategy".
"""

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

# One BLAS thread, as the Rust solver has one thread: the matrices here are tiny (SLSQP's QP of
# 2 N + 1 variables), and a threaded OpenBLAS on them only spins, the more so on a loaded machine
# (scipy 1.17's SLSQP ran 10 to 20 times slower with the default threads here).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

# ---------------------------------------------------------------------------------------------
# The model: plant-sim/model/src/arm.rs (ArmParams::IBM7535, IBM7535_FRICTION), friction.rs.

L1, LC2, M2, XI1, I2 = 0.4, 0.161, 21.0, 1.6, 0.273
BOUNDS = np.array([25.0, 9.0])
# friction.rs: half-width of the stick band, decay time constant in it, "at rest" level.
DV, TAU, V_CREEP = 0.01, 0.05, 1e-7
# sens.rs: the velocity at which f is evaluated on either side of a reversal.
SIDE_VELOCITY = 1e-6

# Constant parts of M(theta2) and of h = m2 l1 lc2 sin(theta2), grouped as Rust evaluates them
# (left to right) so that the rounding is the same.
M22 = M2 * LC2 * LC2 + I2
LC2SQ = LC2 * LC2
L1LC2 = L1 * LC2
L1SQ_LC2SQ = L1 * L1 + LC2 * LC2
TWO_L1LC2 = 2.0 * L1 * LC2
H0 = M2 * L1 * LC2


class Arm:
    """The two-link arm, `x = [theta1, theta2, theta1', theta2']`, `u = [tau1, tau2]`."""

    def __init__(self, friction):
        self.friction = friction
        self.visc = (0.025, 0.005) if friction else (0.0, 0.0)
        self.coul = (0.05, 0.15) if friction else (0.0, 0.0)

    # -- f(x, u), scalar (used in the step loop) -------------------------------------------
    def accel(self, q2, w1, w2, u1, u2):
        """Joint accelerations: M(q2) a = u - T(x) - F_c."""
        c2 = math.cos(q2)
        m12 = M2 * (LC2SQ + L1LC2 * c2) + I2
        m11 = XI1 + M2 * (L1SQ_LC2SQ + TWO_L1LC2 * c2) + I2
        h = H0 * math.sin(q2)
        # bias_torques: -h w2^2 - 2 h w1 w2 + g1 + v1 w1, h w1^2 + g2 + v2 w2 (g = 0).
        t1 = -h * w2 * w2 - 2.0 * h * w1 * w2 + 0.0 + self.visc[0] * w1
        t2 = h * w1 * w1 + 0.0 + self.visc[1] * w2
        r1, r2 = u1 - t1, u2 - t2
        if not self.friction:
            det = m11 * M22 - m12 * m12
            return (M22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det
        a, _fc, _modes = coulomb_accelerations(m11, m12, M22, r1, r2, w1, w2, self.coul)
        return a

    def rk4_step(self, x, u1, u2, h):
        """One classical RK4 step (integrate.rs rk4_step); also the stage states and slopes."""
        half = 0.5 * h
        x1, x2, x3, x4 = x
        a1, b1 = self.accel(x2, x3, x4, u1, u2)
        k1 = (x3, x4, a1, b1)
        s2 = (x1 + x3 * half, x2 + x4 * half, x3 + a1 * half, x4 + b1 * half)
        a2, b2 = self.accel(s2[1], s2[2], s2[3], u1, u2)
        k2 = (s2[2], s2[3], a2, b2)
        s3 = (x1 + k2[0] * half, x2 + k2[1] * half, x3 + a2 * half, x4 + b2 * half)
        a3, b3 = self.accel(s3[1], s3[2], s3[3], u1, u2)
        k3 = (s3[2], s3[3], a3, b3)
        s4 = (x1 + k3[0] * h, x2 + k3[1] * h, x3 + a3 * h, x4 + b3 * h)
        a4, b4 = self.accel(s4[1], s4[2], s4[3], u1, u2)
        k4 = (s4[2], s4[3], a4, b4)
        w = h / 6.0
        xn = (x1 + (x3 + s2[2] * 2.0 + s3[2] * 2.0 + s4[2]) * w,
              x2 + (x4 + s2[3] * 2.0 + s3[3] * 2.0 + s4[3]) * w,
              x3 + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * w,
              x4 + (b1 + b2 * 2.0 + b3 * 2.0 + b4) * w)
        return xn, (x, s2, s3, s4), (k1, k2, k3, k4)

    def f(self, x, u):
        a1, a2 = self.accel(x[1], x[2], x[3], u[0], u[1])
        return np.array([x[2], x[3], a1, a2])

    # -- df/dx, df/du, vectorized over many points ------------------------------------------
    def jacobians(self, X, U):
        """Analytic Jacobians (arm.rs `jacobians`) at states X (..., 4) and inputs U (..., 2):
        A (..., 4, 4), B (..., 4, 2). With `w = u - T(x) - F_c`, a = M^-1 w,
        da = M^-1 (dw - dM a). Coulomb friction is c sign(v) away from the stick band; points
        inside it are redone by `_jacobian_modes`."""
        q2, w1, w2 = X[..., 1], X[..., 2], X[..., 3]
        c2, s2 = np.cos(q2), np.sin(q2)
        m12 = M2 * (LC2SQ + L1LC2 * c2) + I2
        m11 = XI1 + M2 * (L1SQ_LC2SQ + TWO_L1LC2 * c2) + I2
        det = m11 * M22 - m12 * m12
        inv = np.empty(q2.shape + (2, 2))
        inv[..., 0, 0] = M22 / det
        inv[..., 0, 1] = -m12 / det
        inv[..., 1, 0] = -m12 / det
        inv[..., 1, 1] = m11 / det
        h, dh = H0 * s2, H0 * c2
        v1, v2 = self.visc
        wt = np.empty(q2.shape + (2,))
        wt[..., 0] = U[..., 0] - (-h * w2 * w2 - 2.0 * h * w1 * w2 + v1 * w1)
        wt[..., 1] = U[..., 1] - (h * w1 * w1 + v2 * w2)
        if self.friction:
            wt[..., 0] -= self.coul[0] * np.where(w1 >= 0, 1.0, -1.0)
            wt[..., 1] -= self.coul[1] * np.where(w2 >= 0, 1.0, -1.0)
        acc = np.einsum("...ij,...j->...i", inv, wt)
        # dT/dx (2 x 4), columns q1, q2, w1, w2 (gravity 0).
        dt = np.zeros(q2.shape + (2, 4))
        dt[..., 0, 1] = -dh * w2 * w2 - 2.0 * dh * w1 * w2
        dt[..., 0, 2] = -2.0 * h * w2 + v1
        dt[..., 0, 3] = -2.0 * h * w2 - 2.0 * h * w1
        dt[..., 1, 1] = dh * w1 * w1
        dt[..., 1, 2] = 2.0 * h * w1
        dt[..., 1, 3] = v2
        # dM/dq2 a.
        dma = np.empty(q2.shape + (2,))
        dma[..., 0] = -H0 * s2 * (2.0 * acc[..., 0] + acc[..., 1])
        dma[..., 1] = -H0 * s2 * acc[..., 0]
        dacc = -(inv @ dt)
        dacc[..., :, 1] -= np.einsum("...ij,...j->...i", inv, dma)
        A = np.zeros(q2.shape + (4, 4))
        A[..., 0, 2] = 1.0
        A[..., 1, 3] = 1.0
        A[..., 2:, :] = dacc
        B = np.zeros(q2.shape + (4, 2))
        B[..., 2:, :] = inv
        if self.friction:
            band = (np.abs(w1) < DV) | (np.abs(w2) < DV)
            for idx in zip(*np.nonzero(band)):
                A[idx], B[idx] = self._jacobian_modes(X[idx], U[idx])
        return A, B

    def _jacobian_modes(self, x, u):
        """Inside the stick band: the exact derivative of the stick/slip combination that
        `coulomb_accelerations` selects at (x, u). A slipping joint's friction is constant, a
        sticking joint's acceleration is -v/TAU; the other unknowns solve lhs z = rhs."""
        q2, w1, w2 = x[1], x[2], x[3]
        c2, s2 = math.cos(q2), math.sin(q2)
        m12 = M2 * (LC2SQ + L1LC2 * c2) + I2
        m11 = XI1 + M2 * (L1SQ_LC2SQ + TWO_L1LC2 * c2) + I2
        m = np.array([[m11, m12], [m12, M22]])
        dm = -H0 * s2 * np.array([[2.0, 1.0], [1.0, 0.0]])  # dM/dq2
        h, dh = H0 * s2, H0 * c2
        v1, v2 = self.visc
        t1 = -h * w2 * w2 - 2.0 * h * w1 * w2 + v1 * w1
        t2 = h * w1 * w1 + v2 * w2
        acc, fc, modes = coulomb_accelerations(
            m11, m12, M22, u[0] - t1, u[1] - t2, w1, w2, self.coul
        )
        acc = np.array(acc)
        # d(u - T)/d(q1, q2, w1, w2, u1, u2).
        dfv = np.array([
            [0.0, -(-dh * w2 * w2 - 2.0 * dh * w1 * w2), -(-2.0 * h * w2 + v1),
             -(-2.0 * h * w2 - 2.0 * h * w1), 1.0, 0.0],
            [0.0, -(dh * w1 * w1), -(2.0 * h * w1), -v2, 0.0, 1.0],
        ])
        stick = [md[0] == "stick" for md in modes]
        # da_j/dp of a sticking joint: -1/TAU in its velocity column.
        da_stick = np.zeros((2, 6))
        for j in range(2):
            if stick[j]:
                da_stick[j, 2 + j] = -1.0 / TAU
        lhs = np.zeros((2, 2))
        z = np.zeros(2)
        drhs = dfv.copy()
        dlhs_q2 = np.zeros((2, 2))
        for i in range(2):
            for j in range(2):
                if stick[j]:
                    drhs[i] -= m[i, j] * da_stick[j]
                    drhs[i, 1] -= dm[i, j] * acc[j]
                else:
                    lhs[i, j] = m[i, j]
                    dlhs_q2[i, j] = dm[i, j]
            if stick[i]:
                lhs[i, i] += 1.0
        for i in range(2):
            z[i] = fc[i] if stick[i] else acc[i]
        dz = drhs.copy()
        dz[:, 1] -= dlhs_q2 @ z
        dz = np.linalg.solve(lhs, dz)
        da = np.where(np.array(stick)[:, None], da_stick, dz)
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        A[2:, :] = da[:, :4]
        B = np.zeros((4, 2))
        B[2:, :] = da[:, 4:]
        return A, B

    # -- sens.rs `saltation`: a velocity reversal across the Coulomb jump ------------------
    def saltation(self, x, xn, u):
        for j in (2, 3):
            v0, v1 = x[j], xn[j]
            if not (v0 * v1 < 0.0 and abs(v0) > SIDE_VELOCITY and abs(v1) > SIDE_VELOCITY):
                continue
            theta = v0 / (v0 - v1)
            xc = np.array(x) + (np.array(xn) - np.array(x)) * theta

            def at(v):
                y = xc.copy()
                y[j] = v
                return self.f(y, u)

            s0, s1 = math.copysign(1.0, v0), math.copysign(1.0, v1)
            f_minus, f_plus = at(SIDE_VELOCITY * s0), at(SIDE_VELOCITY * s1)
            wide = (at(3.0 * SIDE_VELOCITY * s1) - at(3.0 * SIDE_VELOCITY * s0)) / 3.0
            jump = (f_plus - f_minus - wide) * 1.5
            scale = max(np.linalg.norm(f_minus), np.linalg.norm(f_plus), 1e-300)
            rate = f_minus[j]
            if np.linalg.norm(jump) <= 1e-7 * scale or abs(rate) < 1e-12:
                continue
            s = np.eye(4)
            s[:, j] += jump / rate
            return s
        return None


def coulomb_accelerations(m11, m12, m22, f1, f2, v1, v2, c):
    """friction.rs `coulomb_accelerations`: M a = f - F_c with Karnopp's stick band. Returns
    (accelerations, Coulomb forces, modes), a mode being ("slip", F_c) or ("stick", a)."""
    m = ((m11, m12), (m12, m22))
    f, v = (f1, f2), (v1, v2)
    radix = [1, 1]
    for i in range(2):
        if c[i] > 0.0 and abs(v[i]) < DV:
            radix[i] = 3 if abs(v[i]) < V_CREEP else 2
    fallback = None
    for code in range(radix[0] * radix[1]):
        modes, rest = [], code
        for i in range(2):
            choice = rest % radix[i]
            rest //= radix[i]
            if radix[i] == 1:
                modes.append(("slip", c[i] * math.copysign(1.0, v[i]) if c[i] > 0.0 else 0.0))
            elif choice == 0:
                modes.append(("stick", -v[i] / TAU))
            elif radix[i] == 2:
                modes.append(("slip", c[i] * math.copysign(1.0, v[i])))
            elif choice == 1:
                modes.append(("slip", c[i]))
            else:
                modes.append(("slip", -c[i]))
        sol = _solve_modes(m, f, modes)
        if sol is None:
            continue
        a, fc = sol
        ok = True
        for i in range(2):
            kind, val = modes[i]
            if radix[i] == 1 or (radix[i] == 2 and kind == "slip"):
                continue
            if kind == "stick":
                ok &= abs(fc[i]) <= c[i] * (1.0 + 1e-12) and (radix[i] == 3 or fc[i] * v[i] >= 0.0)
            else:
                ok &= val * a[i] > 0.0
        if ok:
            return a, fc, modes
        if fallback is None:
            fallback = (a, fc, modes)
    return fallback if fallback is not None else ((0.0, 0.0), (0.0, 0.0), modes)


def _solve_modes(m, f, modes):
    """friction.rs `solve`: per joint a_i or F_c,i known; nalgebra's 2 x 2 try_inverse."""
    lhs = [[0.0, 0.0], [0.0, 0.0]]
    rhs = [f[0], f[1]]
    for i in range(2):
        for j in range(2):
            if modes[j][0] == "slip":
                lhs[i][j] = m[i][j]
            else:
                rhs[i] -= m[i][j] * modes[j][1]
        if modes[i][0] == "slip":
            rhs[i] -= modes[i][1]
        else:
            lhs[i][i] += 1.0
    det = lhs[0][0] * lhs[1][1] - lhs[1][0] * lhs[0][1]
    if det == 0.0:
        return None
    i00, i01, i10, i11 = lhs[1][1] / det, -lhs[0][1] / det, -lhs[1][0] / det, lhs[0][0] / det
    z = (i00 * rhs[0] + i01 * rhs[1], i10 * rhs[0] + i11 * rhs[1])
    a, fc = [0.0, 0.0], [0.0, 0.0]
    for i in range(2):
        if modes[i][0] == "slip":
            a[i], fc[i] = z[i], modes[i][1]
        else:
            a[i], fc[i] = modes[i][1], z[i]
    return tuple(a), tuple(fc)


# ---------------------------------------------------------------------------------------------
# The RK4 map and its sensitivities (segments.rs `simulate_segments`, sens.rs `rk4_step_sens`).

class Problem:
    def __init__(self, arm, x0, xf, n, substeps):
        self.arm, self.n, self.s = arm, n, substeps
        self.x0, self.xf = tuple(x0), np.array(xf, dtype=float)
        self.np = 2 * n + 1

    def inputs(self, p):
        """Physical inputs per interval (N x 2) from the variables."""
        return np.asarray(p[:-1]).reshape(self.n, 2) * BOUNDS

    def simulate(self, u, tf, record=False):
        """States only: x(t_f) for inputs u (N x 2, N m) at t_f. With `record` also every
        step's stage states and slopes, and the saltation matrices of reversals."""
        arm, x = self.arm, self.x0
        h = tf / self.n / self.s
        stages, slopes, salt = [], [], {}
        for k in range(self.n):
            u1, u2 = float(u[k, 0]), float(u[k, 1])
            for _ in range(self.s):
                xn, st, sl = arm.rk4_step(x, u1, u2, h)
                if record:
                    stages.append(st)
                    slopes.append(sl)
                    if arm.friction:
                        m = arm.saltation(x, xn, (u1, u2))
                        if m is not None:
                            salt[len(stages) - 1] = m
                x = xn
        return np.array(x), stages, slopes, salt, h

    def terminal(self, p):
        x, *_ = self.simulate(self.inputs(p), p[-1])
        return x - self.xf

    def terminal_and_sens(self, p):
        """x(t_f) - x_f and its exact derivative (4 x (2 N + 1)) with respect to p.

        Per step, with A_j, B_j the Jacobians at stage j and k_j its slope (sens.rs):
        dk1 = A1 dx + B1 du, dk2 = A2 (dx + h/2 dk1 + dh/2 k1) + B2 du, dk3 likewise from k2,
        dk4 = A4 (dx + h dk3 + dh k3) + B4 du, dx+ = dx + dh/6 sum k + h/6 (dk1 + 2 dk2 +
        2 dk3 + dk4): linear in (dx, du, dh), so its three blocks (4 x 4, 4 x 2, 4 x 1) are
        formed for all steps at once, and the sensitivity matrix goes through them step by
        step (the input columns of the step's interval, and t_f with dh/dt_f = 1 / (N S))."""
        n, s = self.n, self.s
        u = self.inputs(p)
        x, stages, slopes, salt, h = self.simulate(u, p[-1], record=True)
        X = np.array(stages)  # (N S, 4 stages, 4)
        K = np.array(slopes)  # (N S, 4 stages, 4)
        U = np.repeat(u, s, axis=0)[:, None, :].repeat(4, axis=1)
        A, B = self.arm.jacobians(X, U)  # (N S, 4, 4, 4), (N S, 4, 4, 2)
        # One RK4 step's derivatives (sens.rs), for all steps at once.
        eye = np.eye(4)
        half = 0.5 * h
        a1, a2, a3, a4 = (A[:, j] for j in range(4))
        b1, b2, b3, b4 = (B[:, j] for j in range(4))
        k1, k2, k3, k4 = (K[:, j] for j in range(4))
        k2x = a2 @ (eye + a1 * half)
        k2u = a2 @ b1 * half + b2
        k2h = np.einsum("sij,sj->si", a2, k1) * 0.5
        k3x = a3 @ (eye + k2x * half)
        k3u = a3 @ k2u * half + b3
        k3h = np.einsum("sij,sj->si", a3, k2 * 0.5 + k2h * half)
        k4x = a4 @ (eye + k3x * h)
        k4u = a4 @ k3u * h + b4
        k4h = np.einsum("sij,sj->si", a4, k3 + k3h * h)
        w = h / 6.0
        dx = eye + (a1 + 2.0 * k2x + 2.0 * k3x + k4x) * w
        # d x+/d p: the input columns through u = b .* p, t_f through dh/dt_f = 1 / (N S).
        du = (b1 + 2.0 * k2u + 2.0 * k3u + k4u) * w * BOUNDS
        dh = ((k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0 + (2.0 * k2h + 2.0 * k3h + k4h) * w) / (n * s)
        # The sensitivity matrix through the steps.
        sens = np.zeros((4, self.np))
        step = 0
        for k in range(n):
            cols = slice(2 * k, 2 * k + 2)
            for _ in range(s):
                sens = dx[step] @ sens
                sens[:, cols] += du[step]
                sens[:, -1] += dh[step]
                if step in salt:
                    sens = salt[step] @ sens
                step += 1
        return x - self.xf, sens


def default_guess(arm, x0, xf, n):
    """param.rs `default_guess`: each input +-b_i toward its joint's target for the first half,
    the opposite for the second (0 on the middle interval of an odd N, 0 for a joint that does not
    move); t_f the double-integrator estimate 2 sqrt(|dq_i| / (|B_ii(x0)| b_i)), B = df/du at x0
    with the inputs at their bounds the way each joint must go. Returns (scaled u (N x 2), t_f)."""
    dq = np.array(xf[:2]) - np.array(x0[:2])
    push = np.where(dq < 0.0, -BOUNDS, BOUNDS)
    A, B = arm.jacobians(np.array(x0, dtype=float)[None], push[None])
    B = B[0]
    tf, direction = 0.0, np.zeros(2)
    for i in range(2):
        acc = abs(B[2 + i, i]) * BOUNDS[i]
        if dq[i] != 0.0 and acc > 0.0:
            tf = max(tf, 2.0 * math.sqrt(abs(dq[i]) / acc))
            direction[i] = math.copysign(1.0, dq[i]) * math.copysign(1.0, B[2 + i, i])
    if not (math.isfinite(tf) and tf > 0.0):
        tf = 1.0
    u = np.array([direction if 2 * k < n else (np.zeros(2) if 2 * k + 1 == n else -direction)
                  for k in range(n)])
    return u, tf


# ---------------------------------------------------------------------------------------------
# SLSQP

FEASIBLE = 1e-6   # |x(t_f) - x_f| of an iterate that counts as feasible
WITHIN = 1e-3     # ... and t_f within 0.1 % of Rust's


def solve_slsqp(prob, u0, tf0, tf_rust, maxiter, ftol, max_seconds, tf_same=None):
    """SLSQP from (u0, tf0); returns a dict with the time at which an iterate first was feasible
    and within 0.1 % of tf_rust (and of tf_same, Rust's t_f from the same start, if given), the
    end, and the counts. The run is stopped after max_seconds (SLSQP has no time limit: the
    callback raises StopIteration)."""
    cache = {}
    counts = {"sens": 0}

    def sens_at(p):
        key = p.tobytes()
        if key not in cache:
            cache.clear()
            counts["sens"] += 1
            cache[key] = prob.terminal_and_sens(p)
        return cache[key]

    grad_tf = np.zeros(prob.np)
    grad_tf[-1] = 1.0
    rec = {"reached_s": None, "reached_tf": None, "nit": 0, "overhead_s": 0.0, "capped": False,
           "best_feasible_tf": None, "reached_same_s": None, "reached_same_tf": None}

    t0 = time.perf_counter()

    def callback(p):
        # Feasibility of the iterate: SLSQP has just evaluated the constraints and their
        # Jacobian here, so this is the cached value; a miss is timed and not counted.
        c0 = time.perf_counter()
        hit = p.tobytes() in cache
        err = np.linalg.norm(sens_at(p)[0]) if hit else np.linalg.norm(prob.terminal(p))
        rec["nit"] += 1
        if not hit:
            rec["overhead_s"] += time.perf_counter() - c0
        if err <= FEASIBLE and (rec["best_feasible_tf"] is None or p[-1] < rec["best_feasible_tf"]):
            rec["best_feasible_tf"] = float(p[-1])
        if (rec["reached_s"] is None and err <= FEASIBLE
                and p[-1] <= tf_rust * (1.0 + WITHIN)):
            rec["reached_s"] = c0 - t0 - rec["overhead_s"]
            rec["reached_tf"] = float(p[-1])
        if (tf_same is not None and rec["reached_same_s"] is None and err <= FEASIBLE
                and p[-1] <= tf_same * (1.0 + WITHIN)):
            rec["reached_same_s"] = c0 - t0 - rec["overhead_s"]
            rec["reached_same_tf"] = float(p[-1])
        if c0 - t0 - rec["overhead_s"] > max_seconds:
            rec["capped"] = True
            raise StopIteration

    res = minimize(
        lambda p: (p[-1], grad_tf),
        np.concatenate([u0.ravel(), [tf0]]),
        jac=True,
        method="SLSQP",
        bounds=[(-1.0, 1.0)] * (2 * prob.n) + [(1e-3 * tf0, 100.0 * tf0)],
        constraints=[{"type": "eq", "fun": lambda p: sens_at(p)[0],
                      "jac": lambda p: sens_at(p)[1]}],
        callback=callback,
        options={"maxiter": maxiter, "ftol": ftol},
    )
    total = time.perf_counter() - t0 - rec["overhead_s"]
    err = float(np.linalg.norm(prob.terminal(res.x)))
    return {
        "reached_s": rec["reached_s"],
        "reached_tf": rec["reached_tf"],
        "reached_same_start_s": rec["reached_same_s"],
        "reached_same_start_tf": rec["reached_same_tf"],
        "total_s": total,
        "tf_end": float(res.x[-1]),
        "terminal_error_end": err,
        "feasible_end": err <= FEASIBLE,
        "best_feasible_tf": rec["best_feasible_tf"],
        "iterations": int(res.nit),
        "sensitivity_evaluations": counts["sens"],
        "success": bool(res.success),
        "stopped_at_time_cap": rec["capped"],
        "message": str(res.message),
    }


# ---------------------------------------------------------------------------------------------
# Rust

def run_rust(binary, model, xf, n, substeps, runs, init=None):
    """`controller trajopt ... --json` `runs` times (with `--init FILE` if given): the last JSON,
    the medians of its `seconds` and of the process wall time. Exit 3 (not converged, the best
    feasible point written) is a result too."""
    cmd = [binary, "trajopt", "--model", model, "--x0", "0,0,0,0",
           "--xf", ",".join(repr(float(v)) for v in xf), "--intervals", str(n),
           "--substeps", str(substeps), "--json"]
    if init is not None:
        cmd += ["--init", init]
    secs, walls, out = [], [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        walls.append(time.perf_counter() - t0)
        if r.returncode not in (0, 3):
            sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
        out = json.loads(r.stdout)
        secs.append(out["seconds"])
    return out, statistics.median(secs), statistics.median(walls), cmd


# ---------------------------------------------------------------------------------------------

PROBLEMS = [
    # (model, xf, N)
    ("ibm7535", (0.975, 0.0, 0.0, 0.0), 20),
    ("ibm7535", (1.5, 0.0, 0.0, 0.0), 20),
    ("ibm7535", (0.3, 0.0, 0.0, 0.0), 20),
    ("ibm7535", (0.0, 1.0, 0.0, 0.0), 20),
    ("ibm7535", (0.5, -1.0, 0.0, 0.0), 20),
    ("ibm7535", (0.975, 0.0, 0.0, 0.0), 40),
    ("ibm7535-friction", (0.975, 0.0, 0.0, 0.0), 20),
]
QUICK = [0, 5]


def fd_check(prob, p, eps=1e-6):
    """Max over columns of |FD - exact|_inf / (1 + |exact|_inf), central differences."""
    _, sens = prob.terminal_and_sens(p)
    worst = 0.0
    for j in range(prob.np):
        dp = np.zeros(prob.np)
        dp[j] = eps
        fd = (prob.terminal(p + dp) - prob.terminal(p - dp)) / (2.0 * eps)
        worst = max(worst, np.max(np.abs(fd - sens[:, j])) / (1.0 + np.max(np.abs(sens[:, j]))))
    return worst


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default="target/release/controller")
    ap.add_argument("--runs", type=int, default=5, help="Rust runs per problem (median)")
    ap.add_argument("--quick", action="store_true", help="0.975 rad at N = 20 and 40 only")
    ap.add_argument("--substeps", type=int, default=10)
    ap.add_argument("--maxiter", type=int, default=1000, help="SLSQP iteration cap")
    ap.add_argument("--ftol", type=float, default=1e-10, help="SLSQP ftol")
    ap.add_argument("--max-seconds", type=float, default=60.0,
                    help="stop an SLSQP run after this long (s)")
    ap.add_argument("--out", default="target/timeopt-scipy.json")
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}; "
          f"Rust: {args.bin} (median of {args.runs} runs); S = {args.substeps}")
    rows = []
    for idx in (QUICK if args.quick else range(len(PROBLEMS))):
        model, xf, n = PROBLEMS[idx]
        arm = Arm(friction=model.endswith("friction"))
        prob = Problem(arm, (0.0, 0.0, 0.0, 0.0), xf, n, args.substeps)
        label = f"{model} N={n} xf=[{', '.join(f'{v:g}' for v in xf)}]"
        print(f"\n== {label}")
        rust, rust_s, rust_wall, cmd = run_rust(args.bin, model, xf, n, args.substeps, args.runs)
        tf_rust = rust["t_final"]
        print(f"rust: t_f {tf_rust:.6f} s, converged {rust['converged']}, median {rust_s:.4f} s "
              f"(strategy), {rust_wall:.4f} s (process wall)")
        # Consistency: Rust's control through this RK4 map.
        x_end, *_ = prob.simulate(np.array(rust["u"]), tf_rust)
        err_py = float(np.linalg.norm(x_end - prob.xf))
        err_rs = rust["terminal_error_rk4"]
        print(f"consistency: |x(t_f) - x_f| of Rust's u at its t_f: numpy {err_py:.6e}, "
              f"Rust terminal_error_rk4 {err_rs:.6e}, difference {abs(err_py - err_rs):.1e}")
        if not abs(err_py - err_rs) <= 1e-9:
            sys.exit("the numpy RK4 map does not reproduce Rust's: stopping")
        # The start, and the sensitivities there against finite differences.
        u0, tf0 = default_guess(arm, prob.x0, xf, n)
        p0 = np.concatenate([u0.ravel(), [tf0]])
        # A generic interior point near the guess too (the guess is at the bounds).
        pg = p0.copy()
        pg[:-1] = 0.9 * p0[:-1] + 0.05 * np.sin(0.7 * np.arange(2 * n) + 0.3)
        fd0, fdg = fd_check(prob, p0), fd_check(prob, pg)
        print(f"start (param::default_guess, reimplemented; trajopt does not print its own): "
              f"t_f {tf0:.6f} s, u/b first half {u0[0].tolist()}, second half "
              f"{u0[-1].tolist()}")
        print(f"sensitivities vs central differences: max rel. difference {fd0:.1e} at the "
              f"start, {fdg:.1e} at a nearby interior point")
        # Rust from the same start: the guess as a trajopt --init file (one SQP run).
        guess_path = os.path.join(os.path.dirname(os.path.abspath(args.out)),
                                  f"timeopt-scipy-guess-{idx}.json")
        os.makedirs(os.path.dirname(guess_path), exist_ok=True)
        with open(guess_path, "w") as fh:
            json.dump({"u": (u0 * BOUNDS).tolist(), "t_final": tf0}, fh)
        same, same_s, same_wall, same_cmd = run_rust(args.bin, model, xf, n, args.substeps,
                                                     args.runs, init=guess_path)
        print(f"rust from the same start (--init, one SQP run): t_f {same['t_final']:.6f} s "
              f"({100 * (same['t_final'] / tf_rust - 1):+.4f} % vs the strategy), stop "
              f"{same.get('stop')}, {same['iterations']} iterations, median {same_s:.4f} s")
        sp = solve_slsqp(prob, u0, tf0, tf_rust, args.maxiter, args.ftol, args.max_seconds,
                         tf_same=same["t_final"])
        reached = sp["reached_s"] is not None
        ratio = sp["reached_s"] / rust_s if reached else None
        # Same start: SLSQP timed to within 0.1 % of the t_f Rust's run from it reaches.
        reached_same = sp["reached_same_start_s"]
        ratio_same = reached_same / same_s if reached_same is not None else None
        print(f"scipy SLSQP: {sp['iterations']} iterations, {sp['sensitivity_evaluations']} "
              f"simulations with sensitivities, {sp['total_s']:.3f} s, ends at t_f "
              f"{sp['tf_end']:.6f} s ({100 * (sp['tf_end'] / tf_rust - 1):+.3f} % vs Rust), "
              f"|x(t_f) - x_f| {sp['terminal_error_end']:.1e}, success {sp['success']} "
              f"({sp['message']})")
        if reached_same is not None:
            print(f"  within 0.1 % of the t_f of Rust's run from the same start and feasible "
                  f"after {reached_same:.3f} s (t_f {sp['reached_same_start_tf']:.6f}): ratio "
                  f"scipy/Rust, same start {ratio_same:.1f}")
        else:
            print("  never within 0.1 % of the t_f of Rust's run from the same start")
        if reached:
            print(f"  within 0.1 % of Rust's best t_f and feasible after {sp['reached_s']:.3f} s "
                  f"(t_f {sp['reached_tf']:.6f}): ratio scipy/Rust, strategy {ratio:.1f}")
        else:
            why = (f"stopped at the {args.max_seconds:g} s cap" if sp["stopped_at_time_cap"]
                   else "converged" if sp["success"] else "stopped: " + sp["message"])
            state = ("a local minimum or stall" if sp["feasible_end"]
                     else f"infeasible, |x(t_f) - x_f| {sp['terminal_error_end']:.1e}")
            print(f"  not reached: SLSQP {why} at t_f {sp['tf_end']:.6f} s "
                  f"({100 * (sp['tf_end'] / tf_rust - 1):+.2f} % vs Rust), {state}, "
                  f"after {sp['total_s']:.2f} s; best feasible iterate: t_f "
                  + (f"{sp['best_feasible_tf']:.6f} s" if sp["best_feasible_tf"] else "none"))
        rows.append({
            "model": model, "intervals": n, "substeps": args.substeps, "x0": [0.0] * 4,
            "xf": list(xf), "rust_cmd": cmd, "rust_t_final": tf_rust,
            "rust_converged": rust["converged"], "rust_median_s": rust_s,
            "rust_median_wall_s": rust_wall, "rust_runs": args.runs,
            "consistency_numpy_terminal_error": err_py, "consistency_rust_terminal_error_rk4": err_rs,
            "fd_check_start": fd0, "fd_check_interior": fdg, "start_t_final": tf0,
            "rust_same_start_cmd": same_cmd, "rust_same_start_t_final": same["t_final"],
            "rust_same_start_stop": same.get("stop"),
            "rust_same_start_iterations": same["iterations"],
            "rust_same_start_median_s": same_s, "rust_same_start_median_wall_s": same_wall,
            "scipy": sp, "ratio": ratio, "ratio_same_start": ratio_same,
            "ratio_wall": sp["reached_s"] / rust_wall if reached else None,
        })
    print("\n  N  target         model             Rust t_f  strategy s  same start: t_f  "
          "s        SLSQP t_f  to 0.1 % s (same start)  ratio: same start  strategy")
    for r in rows:
        sp = r["scipy"]
        tgt = "[" + ",".join(f"{v:g}" for v in r["xf"]) + "]"
        reach = f"{sp['reached_s']:10.3f}" if sp["reached_s"] is not None else "   not rch"
        reach_same = (f"{sp['reached_same_start_s']:7.3f}"
                      if sp["reached_same_start_s"] is not None else "not rch")
        rat = f"{r['ratio']:8.1f}" if r["ratio"] is not None else "     n/a"
        rs = (f"{r['ratio_same_start']:17.1f}" if r["ratio_same_start"] is not None
              else "              n/a")
        print(f"{r['intervals']:3d}  {tgt:14s} {r['model']:16s} {r['rust_t_final']:9.6f} "
              f"{r['rust_median_s']:10.3f}  {r['rust_same_start_t_final']:15.6f} "
              f"{r['rust_same_start_median_s']:7.4f} {sp['tf_end']:10.6f} {reach} ({reach_same})"
              f" {rs}  {rat}")
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    same = [r["ratio_same_start"] for r in rows if r["ratio_same_start"] is not None]
    missing = len(rows) - len(ratios)
    print(("least ratio scipy/Rust, same start: " + (f"{min(same):.1f}" if same else "none")
           + f" ({len(same)} of {len(rows)} problems)")
          + "; strategy: " + (f"{min(ratios):.1f}" if ratios else "none")
          + (f" ({missing} of {len(rows)} problems not reached by SLSQP)" if missing else ""))
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump({"python": sys.version.split()[0], "numpy": np.__version__,
                   "scipy": scipy.__version__, "rows": rows,
                   "least_ratio": min(ratios) if ratios else None,
                   "least_ratio_same_start": min(same) if same else None}, fh, indent=1)
    print(f"rows written to {args.out}")


if __name__ == "__main__":
    main()

"""Interchangeable CasADi solvers for one tracking OCP, so the MPC can pick the fastest robust one.

Every backend solves the same problem (one formulation, built here once):

    min  Σ_{k=1..N} w_pos·|p_k − p̂_k|² + w_head·(θ_k − θ̂_k)²       (×w_terminal at k = N)
       + Σ_{k=0..N-1} w_omega·ω_k² + w_dv·(v_k − v_{k−1})² + w_domega·(ω_k − ω_{k−1})²
    s.t. unicycle x_{k+1} = f(x_k, u_k) (midpoint rule), x_0 = measured pose,
         v_min ≤ v_k ≤ v_max, |ω_k| ≤ ω_max, |v_k − v_{k−1}| ≤ Δv, |ω_k − ω_{k−1}| ≤ Δω,
         u_{−1} = the last applied command.

The heading reference θ̂ arrives already unwrapped next to the robot's yaw (the tracker does it), so
the quadratic heading term never sees a 2π jump. Parameters are p = [x0 (3), u_{−1} (2), ref (N×3)].

Backends (names for `MPCTracker(solver=...)`; their measured solve times are in docs/speed.md, "MPC backends"):
- "opti-ipopt": Opti + IPOPT, the reference.
- "ipopt": nlpsol + IPOPT on the expanded SX problem, warm-started primal.
- "fatrop": the structure-exploiting interior point; variables declared stage by stage
  (x_0, u_0, x_1, …, x_N), gap constraints x_{k+1} − f(x_k, u_k) followed by the stage's path
  constraints; the rate constraints become stage-local by carrying u_{k−1} in the state.
- "sqp-<qp>" (qrqp, qpoases): sqpmethod, exact Hessian, on the same multiple-shooting NLP
  (qrqp stalls for seconds on hard starts; qpoases works but is slower than IPOPT).
- "rti-<qp>" (qp = daqp, qpoases, osqp, or another dense-capable casadi conic; hpipm would need
  its OCP structure options and is not wired): real-time iteration. One
  Gauss-Newton step per tick on the single-shooting (condensed) problem: the residual vector r(U)
  and its Jacobian are one SX function of the warm start, so the QP is dense in the 2N controls
  with the 2N rate constraints as its only general constraints. `iterations` > 1 makes it a full
  Gauss-Newton SQP (stopping early once a step is below 1e-7).
A "-jit" suffix on an RTI name compiles the QP builder with gcc (casadi jit, shell compiler).
"""

from __future__ import annotations

import os
import sys
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class MPCSpec:
    """Horizon, bounds (rate bounds per step) and weights; the tracker builds it from its kwargs."""

    horizon: int = 20
    dt: float = 0.1
    v_min: float = 0.0
    v_max: float = 1.5
    omega_max: float = 1.0
    dv_max: float = 0.1
    domega_max: float = 0.2
    w_position: float = 10.0
    w_heading: float = 1.0
    w_terminal: float = 5.0
    w_omega: float = 0.05
    w_dv: float = 0.5
    w_domega: float = 0.5

    @property
    def u_lower(self) -> np.ndarray:
        return np.array([self.v_min, -self.omega_max])

    @property
    def u_upper(self) -> np.ndarray:
        return np.array([self.v_max, self.omega_max])

    @property
    def rate(self) -> np.ndarray:
        return np.array([self.dv_max, self.domega_max])

    @property
    def n_params(self) -> int:
        return 5 + 3 * self.horizon


def unicycle_step(x: ca.SX | ca.MX, u: ca.SX | ca.MX, dt: float) -> ca.SX | ca.MX:
    """Midpoint rule: exact for straight motion and far better than Euler on arcs, at Euler's cost."""
    mid = x[2] + 0.5 * dt * u[1]
    return ca.vertcat(x[0] + dt * u[0] * ca.cos(mid), x[1] + dt * u[0] * ca.sin(mid), x[2] + dt * u[1])


def residuals(spec: MPCSpec, states: list, controls: list, previous: list, ref: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """Weighted residuals r with cost = |r|²; states[k] is x_k (k = 0..N), previous[k] is u_{k−1}."""
    n = spec.horizon
    parts = []
    for k in range(1, n + 1):
        w = spec.w_terminal if k == n else 1.0
        e = states[k] - ref[3 * (k - 1) : 3 * k]
        parts += [np.sqrt(w * spec.w_position) * e[0:2], np.sqrt(w * spec.w_heading) * e[2]]
    for k in range(n):
        du = controls[k] - previous[k]
        parts += [np.sqrt(spec.w_omega) * controls[k][1], np.sqrt(spec.w_dv) * du[0], np.sqrt(spec.w_domega) * du[1]]
    return ca.vertcat(*parts)


class MPCSolver(ABC):
    """One way to solve the OCP; returns the control sequence (N, 2), or None when it failed."""

    def __init__(self, spec: MPCSpec) -> None:
        self.spec = spec

    @abstractmethod
    def solve(self, x0: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, guess: np.ndarray) -> np.ndarray | None: ...

    def rollout(self, x0: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """States (N+1, 3) under a control sequence, for warm starts that need states."""
        dt = self.spec.dt
        xs = [np.asarray(x0, dtype=np.float64)]
        for v, w in controls:
            x = xs[-1]
            mid = x[2] + 0.5 * dt * w
            xs.append(np.array([x[0] + dt * v * np.cos(mid), x[1] + dt * v * np.sin(mid), x[2] + dt * w]))
        return np.stack(xs)

    def _params(self, x0: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> np.ndarray:
        return np.concatenate([x0, u_prev, np.asarray(ref, dtype=np.float64).reshape(-1)])

    @staticmethod
    def _finite(u: np.ndarray) -> np.ndarray | None:
        return u if np.isfinite(u).all() else None


class _MultipleShootingNLP(MPCSolver):
    """x = [X (3(N+1)), U (2N)], g = [dynamics gaps (3N, = 0), rate differences (2N)]."""

    plugin = "ipopt"

    def __init__(self, spec: MPCSpec) -> None:
        super().__init__(spec)
        n = spec.horizon
        X = ca.SX.sym("X", 3, n + 1)
        U = ca.SX.sym("U", 2, n)
        P = ca.SX.sym("P", spec.n_params)
        states = [X[:, k] for k in range(n + 1)]
        controls = [U[:, k] for k in range(n)]
        previous = [P[3:5]] + controls[:-1]
        r = residuals(spec, states, controls, previous, P[5:])
        gaps = [states[k + 1] - unicycle_step(states[k], controls[k], spec.dt) for k in range(n)]
        rates = [controls[k] - previous[k] for k in range(n)]
        nlp = {
            "x": ca.vertcat(ca.vec(X), ca.vec(U)),
            "p": P,
            "f": ca.sumsqr(r),
            "g": ca.vertcat(states[0] - P[0:3], *gaps, *rates),
        }
        self.solver = ca.nlpsol("mpc", self.plugin, nlp, self.options())
        ng_eq = 3 * (n + 1)
        rate = np.tile(spec.rate, n)
        self.lbg = np.concatenate([np.zeros(ng_eq), -rate])
        self.ubg = np.concatenate([np.zeros(ng_eq), rate])
        self.lbx = np.concatenate([np.full(3 * (n + 1), -np.inf), np.tile(spec.u_lower, n)])
        self.ubx = np.concatenate([np.full(3 * (n + 1), np.inf), np.tile(spec.u_upper, n)])

    def options(self) -> dict:
        return {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-6, "max_iter": 100},
        }

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, guess: np.ndarray) -> np.ndarray | None:
        n = self.spec.horizon
        w0 = np.concatenate([self.rollout(x0, guess).reshape(-1), guess.reshape(-1)])
        sol = self.solver(
            x0=w0, p=self._params(x0, u_prev, ref), lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg
        )
        if not self.solver.stats()["success"]:
            return None
        return self._finite(np.asarray(sol["x"]).reshape(-1)[3 * (n + 1) :].reshape(n, 2))


class IpoptSolver(_MultipleShootingNLP):
    plugin = "ipopt"


class SqpSolver(_MultipleShootingNLP):
    """sqpmethod (exact Hessian) on the multiple-shooting NLP with a sparse casadi conic."""

    plugin = "sqpmethod"

    def __init__(self, spec: MPCSpec, qp: str = "qrqp") -> None:
        self.qp = qp
        super().__init__(spec)

    def options(self) -> dict:
        qp_opts: dict = {"error_on_fail": False}
        if self.qp == "qpoases":
            qp_opts["printLevel"] = "none"
        elif self.qp == "qrqp":
            qp_opts.update({"print_iter": False, "print_header": False, "print_info": False})
        return {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": 50,
            "qpsol": self.qp,
            "qpsol_options": qp_opts,
        }


class OptiIpoptSolver(MPCSolver):
    """The reference: how the problem reads when written naively with Opti (its solve time: docs/facts.md)."""

    def __init__(self, spec: MPCSpec) -> None:
        super().__init__(spec)
        n = spec.horizon
        opti = ca.Opti()
        self.X, self.U = opti.variable(3, n + 1), opti.variable(2, n)
        self.x0, self.u_prev, self.ref = opti.parameter(3), opti.parameter(2), opti.parameter(3 * n)
        states = [self.X[:, k] for k in range(n + 1)]
        controls = [self.U[:, k] for k in range(n)]
        previous = [self.u_prev] + controls[:-1]
        opti.minimize(ca.sumsqr(residuals(spec, states, controls, previous, self.ref)))
        opti.subject_to(states[0] == self.x0)
        for k in range(n):
            opti.subject_to(states[k + 1] == unicycle_step(states[k], controls[k], spec.dt))
            opti.subject_to(opti.bounded(-spec.rate, controls[k] - previous[k], spec.rate))
            opti.subject_to(opti.bounded(spec.u_lower, controls[k], spec.u_upper))
        opti.solver(
            "ipopt",
            {"expand": True, "print_time": False},
            {"print_level": 0, "sb": "yes", "tol": 1e-6, "max_iter": 100},
        )
        self.opti = opti

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, guess: np.ndarray) -> np.ndarray | None:
        o = self.opti
        o.set_value(self.x0, x0)
        o.set_value(self.u_prev, u_prev)
        o.set_value(self.ref, np.asarray(ref).reshape(-1))
        o.set_initial(self.U, guess.T)
        o.set_initial(self.X, self.rollout(x0, guess).T)
        try:
            sol = o.solve()
        except RuntimeError:
            return None
        return self._finite(np.asarray(sol.value(self.U)).T.reshape(self.spec.horizon, 2))


class FatropSolver(MPCSolver):
    """Stage-wise OCP for fatrop's automatic structure detection; state z = (x, y, θ, v_prev, ω_prev)."""

    def __init__(self, spec: MPCSpec) -> None:
        super().__init__(spec)
        n = spec.horizon
        P = ca.SX.sym("P", spec.n_params)
        z = [ca.SX.sym(f"z{k}", 5) for k in range(n + 1)]
        u = [ca.SX.sym(f"u{k}", 2) for k in range(n)]
        w, g, eq = [z[0]], [], []
        for k in range(n):
            w += [u[k], z[k + 1]]
            g.append(z[k + 1] - ca.vertcat(unicycle_step(z[k][0:3], u[k], spec.dt), u[k]))
            eq += [True] * 5
            g.append(u[k] - z[k][3:5])
            eq += [False] * 2
        r = residuals(spec, [zk[0:3] for zk in z], u, [zk[3:5] for zk in z[:-1]], P[5:])
        nlp = {"x": ca.vertcat(*w), "p": P, "f": ca.sumsqr(r), "g": ca.vertcat(*g)}
        opts = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "structure_detection": "auto",
            "equality": eq,
            "fatrop": {"print_level": 0, "tol": 1e-6, "max_iter": 100},
        }
        self.solver = ca.nlpsol("mpc_fatrop", "fatrop", nlp, opts)
        rate = spec.rate
        self.lbg = np.concatenate([np.r_[np.zeros(5), -rate] for _ in range(n)])
        self.ubg = np.concatenate([np.r_[np.zeros(5), rate] for _ in range(n)])
        inf5 = np.full(5, np.inf)
        self._lbx = np.concatenate([np.zeros(5)] + [np.r_[spec.u_lower, -inf5] for _ in range(n)])
        self._ubx = np.concatenate([np.zeros(5)] + [np.r_[spec.u_upper, inf5] for _ in range(n)])

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, guess: np.ndarray) -> np.ndarray | None:
        n = self.spec.horizon
        states = self.rollout(x0, guess)
        prev = np.vstack([u_prev, guess])
        w0 = [np.r_[states[0], prev[0]]]
        for k in range(n):
            w0 += [guess[k], np.r_[states[k + 1], prev[k + 1]]]
        z0 = np.r_[x0, u_prev]
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:5], ubx[:5] = z0, z0
        sol = self.solver(
            x0=np.concatenate(w0), p=self._params(x0, u_prev, ref), lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg
        )
        if not self.solver.stats()["success"]:
            return None
        x = np.asarray(sol["x"]).reshape(-1)
        idx = np.array([5 + 7 * k + i for k in range(n) for i in range(2)])
        return self._finite(x[idx].reshape(n, 2))


class RTISolver(MPCSolver):
    """Gauss-Newton real-time iteration on the condensed problem, QP solved by a casadi conic."""

    def __init__(self, spec: MPCSpec, qp: str = "qpoases", iterations: int = 1, jit: bool = False) -> None:
        super().__init__(spec)
        n = spec.horizon
        self.iterations = iterations
        U = ca.SX.sym("U", 2 * n)
        P = ca.SX.sym("P", spec.n_params)
        controls = [U[2 * k : 2 * k + 2] for k in range(n)]
        states = [P[0:3]]
        for k in range(n):
            states.append(unicycle_step(states[-1], controls[k], spec.dt))
        r = residuals(spec, states, controls, [P[3:5]] + controls[:-1], P[5:])
        J = ca.jacobian(r, U)
        # Gauss-Newton model of |r(U)|² around the warm start Ū, written in U itself:
        # H = JᵀJ, g = Jᵀ(r − J·Ū); a tiny Levenberg term keeps H positive definite.
        H = J.T @ J + 1e-8 * ca.SX.eye(2 * n)
        g = J.T @ (r - J @ U)
        # jit writes its C source and shared object; keep them out of the working directory.
        fopts = (
            {
                "jit": True,
                "compiler": "shell",
                "jit_cleanup": True,
                "jit_options": {"flags": ["-O2"], "verbose": False, "directory": tempfile.gettempdir() + os.sep},
            }
            if jit
            else {}
        )
        H = ca.densify(H)
        self.qp_data = ca.Function("mpc_gn", [U, P], [H, g], fopts)
        D = np.eye(2 * n) - np.eye(2 * n, k=-2)  # row k: u_k − u_{k−1}; the first pair is offset by u_{−1}
        self.A = ca.DM(D)
        qp_struct = {"h": H.sparsity(), "a": self.A.sparsity()}
        self.conic = ca.conic("mpc_qp", qp, qp_struct, self._qp_options(qp))
        self.lbx = np.tile(spec.u_lower, n)
        self.ubx = np.tile(spec.u_upper, n)
        self._rate = np.tile(spec.rate, n)

    @staticmethod
    def _qp_options(qp: str) -> dict:
        opts: dict = {"error_on_fail": False, "print_time": False}
        if qp == "qpoases":
            opts.update({"printLevel": "none", "sparse": False, "schur": False, "hessian_type": "posdef"})
        elif qp == "osqp":
            opts.update(
                {
                    "osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "polish": False},
                    "warm_start_primal": True,
                }
            )
        return opts

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, ref: np.ndarray, guess: np.ndarray) -> np.ndarray | None:
        p = self._params(x0, u_prev, ref)
        offset = np.zeros_like(self._rate)
        offset[:2] = u_prev
        lba, uba = offset - self._rate, offset + self._rate
        u = np.clip(guess.reshape(-1), self.lbx, self.ubx)
        for _ in range(self.iterations):
            H, g = self.qp_data(u, p)
            sol = self.conic(h=H, g=g, a=self.A, lba=lba, uba=uba, lbx=self.lbx, ubx=self.ubx, x0=u)
            if not self.conic.stats()["success"]:
                return None
            step = np.asarray(sol["x"]).reshape(-1) - u
            u = u + step
            if np.abs(step).max() < 1e-7:  # converged: further Gauss-Newton steps change nothing
                break
        return self._finite(u.reshape(self.spec.horizon, 2))


def make_solver(name: str, spec: MPCSpec, iterations: int = 1) -> MPCSolver:
    """Backend by name, warmed up once; unknown names raise ValueError listing the known ones."""
    with _quiet_stdout():
        solver = _build(name, spec, iterations)
        # The first call allocates solver memory (and makes qpOASES print its banner): do it now,
        # not inside the control loop.
        n = spec.horizon
        solver.solve(np.zeros(3), np.zeros(2), np.zeros((n, 3)), np.zeros((n, 2)))
    return solver


def _build(name: str, spec: MPCSpec, iterations: int) -> MPCSolver:
    fixed = {"opti-ipopt": OptiIpoptSolver, "ipopt": IpoptSolver, "fatrop": FatropSolver}
    if name in fixed:
        return fixed[name](spec)
    if name.startswith("sqp-") and ca.has_conic(name[4:]):
        return SqpSolver(spec, qp=name[4:])
    if name.startswith("rti-"):
        qp, jit = name[4:], False
        if qp.endswith("-jit"):
            qp, jit = qp[:-4], True
        if ca.has_conic(qp):
            return RTISolver(spec, qp=qp, iterations=iterations, jit=jit)
    known = ", ".join(
        [*fixed, "sqp-<qp> (sqp-qrqp, sqp-qpoases)", "rti-<qp> (e.g. rti-daqp, rti-qpoases, rti-osqp, rti-daqp-jit)"]
    )
    raise ValueError(f"unknown MPC solver '{name}'; known: {known}")


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """qpOASES prints its licence banner straight to fd 1 when it first allocates; keep logs clean."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)

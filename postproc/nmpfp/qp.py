"""The convex subproblem of the sequential convex programme (eq. 18 linearised).

At an iterate z₀ with errors E = E(z₀) and sensitivity G = ∂E/∂z (µm, µm per unit z),
the step δ = z − z₀ solves

    min_δ  ‖E + G δ‖² + λ ‖δ‖²
    s.t.   lo ≤ δ ≤ hi,    lo = max(−1, z₀ − ρ) − z₀,  hi = min(1, z₀ + ρ) − z₀

i.e. the box of eq. (17) in scaled units intersected with the trust region of radius
ρ, one box. λ is a small proximal weight: G has zero columns where the drive sticks
(∂d/∂u_a = 1 in eq. 7 cancels the compensation), and λ keeps the step unique there.

Interchangeable back ends with one ``solve(E, G, lo, hi, dd) -> (δ, ok)`` contract
(``dd`` = (∂d/∂ω, ∂d/∂u_a) of eq. (7) along the window, (n_p, 2)):

* :class:`CvxpySparseQP` — the reference ("clarabel"), cvxpy + Clarabel in the *sparse*
  (simultaneous) form, the subproblem as written once in cvxpy: the tangent-linear model of eqs. (15), (7), (8) appears as banded equality
  constraints whose only parameters are the 2·n_p friction derivatives, so the KKT
  system Clarabel factors is banded instead of holding the dense triangle of G.
* :class:`CvxpyQP` — cvxpy + Clarabel in the condensed form ‖E + Gδ‖², G a
  lower-triangular ``cp.Parameter`` (the "obvious" form, kept for comparison).
* :class:`DaqpQP` — the default (:data:`DEFAULT_SOLVER`): the dense form ½δᵀHδ + fᵀδ,
  H = 2(GᵀG + λI), f = 2GᵀE, handed straight to DAQP's active-set solver (no modelling
  layer), warm-started within a window from the previous SCP iteration's active set;
  tested against the cvxpy forms.
* :class:`PiqpQP` — the same dense form, PIQP's dense interior-point solver (its cost does
  not grow with the number of active bounds, which costs an active-set method one
  iteration each when it starts cold).
"""

from __future__ import annotations

import warnings

import numpy as np

from postproc.drive.step import step_coefficients, tangent_advance, tangent_control
from postproc.nmpfp.predict import jacobian_sparsity

SOLVERS = ("clarabel", "clarabel-condensed", "daqp", "piqp")
#: The back end the main job uses: DAQP's exact active-set solution of the dense form, the
#: fastest on the bang-bang steps of this problem; "clarabel" (the subproblem as written in
#: cvxpy) is the reference it is tested against.
DEFAULT_SOLVER = "daqp"


class CvxpySparseQP:
    """The subproblem with the tangent-linear dynamics as constraints (DPP, built once).

    Variables are the window's state sensitivities X = (δP, δω, δq) and δu_c (both
    ×1e3, so δP is in µm), and the step δ (scaled z). With ``w = ∂d/∂ω`` and
    ``v = ∂d/∂u_a`` at step i (parameters)::

        δu_a(i) = F·δx(i) + δu_c(i)                                  eq. (8)
        δx(i+1) = A δx(i) + D (δu_c(i) − w δω(i) − v δu_a(i))        eqs. (6), (7)
        δu_c(i+1) = δu_c(i) + 1e3 Δū δ_i                             eq. (15)
        min ‖E + δP(1 …)‖² + λ‖δ‖²,  lo ≤ δ ≤ hi

    The first two lines are the drive's tangent-linear step
    (:func:`postproc.drive.step.tangent_control`, :func:`~postproc.drive.step.tangent_advance`),
    applied to whole vectors of variables: the compiled rollout runs the same functions.

    Parameters
    ----------
    M : (6, 4) ndarray
        Packed axis model (:func:`postproc.drive.step.pack_matrices`).
    n_p, n_c : int
        Horizons.
    du_max_V : float
        Δū.
    prox_weight : float
        λ.
    solver : str
        cvxpy solver name.
    n_models : int
        Friction models of the cost (E and ``dd`` stacked model after model).
    weighted : bool
        Whether the input-weight block √μ_i·u_c(k+i) follows them (its weights are
        given to :meth:`solve`, they change from window to window).
    """

    def __init__(self, M: np.ndarray, n_p: int, n_c: int, du_max_V: float,
                 prox_weight: float, solver: str = "CLARABEL", n_models: int = 1,
                 weighted: bool = False):
        import cvxpy as cp

        S = step_coefficients(M)
        self.delta = cp.Variable(n_c)
        n_blocks = n_models + (1 if weighted else 0)
        self.E = cp.Parameter(n_blocks * n_p)
        self.w = cp.Parameter(n_blocks * n_p)
        self.v = cp.Parameter(n_blocks * n_p)
        self.lo = cp.Parameter(n_c)
        self.hi = cp.Parameter(n_c)
        m = min(n_c, n_p - 1)                 # increments that reach the horizon
        # the friction models of a robust cost share δ (and δu_c); each has its own
        # tangent-linear dynamics, scaled by 1/√m like E (postproc.nmpfp.predict)
        scale = 1.0 / np.sqrt(n_models)
        uc = cp.Variable(n_p)
        cons = [uc[0] == 0, uc[1:m + 1] == uc[:m] + 1e3 * du_max_V * self.delta[:m],
                self.delta >= self.lo, self.delta <= self.hi]
        if m + 1 < n_p:
            cons.append(uc[m + 1:] == uc[m:-1])   # eq. (13): held after n_c
        residuals = []
        for i in range(n_models):
            rows = slice(i * n_p, (i + 1) * n_p)
            xp, xw, xq = cp.Variable(n_p + 1), cp.Variable(n_p + 1), cp.Variable(n_p + 1)
            ua = tangent_control(S, xp[:-1], xw[:-1], xq[:-1], uc)
            dv = uc - cp.multiply(self.w[rows], xw[:-1]) - cp.multiply(self.v[rows], ua)
            nxt_p, nxt_w, nxt_q = tangent_advance(S, xp[:-1], xw[:-1], xq[:-1], dv)
            cons += [xp[0] == 0, xw[0] == 0, xq[0] == 0,
                     xp[1:] == nxt_p, xw[1:] == nxt_w, xq[1:] == nxt_q]
            residuals.append(self.E[rows] + scale * xp[1:])
        self.s = cp.Parameter(n_p, nonneg=True) if weighted else None
        if weighted:
            # √μ_i·u_c(k+i), V; uc is in mV (postproc.nmpfp.predict); parameter × variable is DPP
            residuals.append(self.E[n_models * n_p:] + cp.multiply(self.s, 1e-3 * uc))
        objective = cp.sum_squares(residuals[0] if n_models == 1 else cp.hstack(residuals))
        if prox_weight > 0:
            objective = objective + prox_weight * cp.sum_squares(self.delta)
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.solver = solver.upper()

    def solve(self, E: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              dd: np.ndarray | None = None,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Solve for δ (``G`` is not used: ``dd`` carries the linearisation).

        ``weights``: √μ_i of the input-weight block, (n_p,), when it has one
        (:meth:`postproc.nmpfp.predict.Predictor.input_weights`).
        """
        if dd is None:
            raise ValueError("CvxpySparseQP needs the friction derivatives dd")
        if self.s is not None:
            if weights is None:
                raise ValueError("CvxpySparseQP with an input weight needs its weights")
            self.s.value = weights
        self.E.value = E
        self.w.value = dd[:, 0]
        self.v.value = dd[:, 1]
        self.lo.value = lo
        self.hi.value = hi
        return _solve(self.problem, self.delta, self.solver, lo, hi)


class CvxpyQP:
    """The subproblem as one parametrised cvxpy problem, re-solved with new values.

    Parameters
    ----------
    n_p, n_c : int
        Horizons (rows and columns of G).
    prox_weight : float
        λ.
    solver : str
        cvxpy solver name ("CLARABEL" by default).
    n_models : int
        Friction models of the cost (G has n_models · n_p rows).
    """

    def __init__(self, n_p: int, n_c: int, prox_weight: float, solver: str = "CLARABEL",
                 n_models: int = 1):
        import cvxpy as cp

        self._rows, self._cols = jacobian_sparsity(n_p, n_c, n_models)
        self.delta = cp.Variable(n_c)
        self.E = cp.Parameter(n_models * n_p)
        self.G = cp.Parameter((n_models * n_p, n_c), sparsity=(self._rows, self._cols))
        self.lo = cp.Parameter(n_c)
        self.hi = cp.Parameter(n_c)
        objective = cp.sum_squares(self.E + self.G @ self.delta)
        if prox_weight > 0:
            objective = objective + prox_weight * cp.sum_squares(self.delta)
        self.problem = cp.Problem(cp.Minimize(objective),
                                  [self.delta >= self.lo, self.delta <= self.hi])
        self.solver = solver.upper()

    def solve(self, E: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              dd: np.ndarray | None = None,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Solve for δ (G holds any input weights); ``ok``: the solver reported optimal."""
        self.E.value = E
        self.G.value_sparse = _coo(G, self._rows, self._cols)
        self.lo.value = lo
        self.hi.value = hi
        with warnings.catch_warnings():
            # cvxpy reads its own sparse parameter back through .value (cvxpy 1.9)
            warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY")
            return _solve(self.problem, self.delta, self.solver, lo, hi)


def _solve(problem, delta, solver: str, lo: np.ndarray, hi: np.ndarray):
    """Solve a built cvxpy subproblem afresh; (step, ok), the step projected onto the box.

    No warm start: reusing solver state from earlier solves made results depend on what
    the process had solved before.
    """
    import cvxpy as cp

    try:
        problem.solve(solver=solver, warm_start=False)
    except cp.error.SolverError:
        return np.zeros_like(lo), False
    d = delta.value
    if problem.status not in ("optimal", "optimal_inaccurate") or d is None \
            or not np.all(np.isfinite(d)):
        return np.zeros_like(lo), False
    # interior-point solutions sit a hair outside the box; project onto it
    return np.clip(d, lo, hi), True


def _coo(G: np.ndarray, rows: np.ndarray, cols: np.ndarray):
    import scipy.sparse as sp

    return sp.coo_array((G[rows, cols], (rows, cols)), shape=G.shape)


class DaqpQP:
    """The subproblem in dense form, solved by DAQP (active set, bounds only).

    Active-set warm start: within a window, each SCP iteration's solve starts from the bounds
    active at the previous iteration's optimum, which DAQP then corrects one bound per
    iteration (cold, a bang-bang step costs hundreds). The guess only decides where the
    search starts: the subproblem is strictly convex, so the optimum is the same to rounding.
    :meth:`reset` forgets it at each window start (:func:`postproc.nmpfp.scp.solve_window`).
    Carrying it on to the next window, shifted, saved a little more but moved butterfly's u_c
    by up to 0.6 V: rounding-level differences of a step flip the SCP's choices where the
    model is indifferent, so results would hang on the solve history; not kept.

    Parameters
    ----------
    n_p, n_c : int
        Horizons.
    prox_weight : float
        λ; must be > 0 so that H is positive definite.
    """

    #: DAQP's constraint flags: active, and active at the lower bound.
    _ACTIVE, _LOWER = 1, 2

    def __init__(self, n_p: int, n_c: int, prox_weight: float):
        import daqp

        if prox_weight <= 0:
            raise ValueError("DaqpQP needs prox_weight > 0 (H must be positive definite)")
        self._daqp = daqp
        self.n_c = n_c
        self.lam = prox_weight
        self._A = np.zeros((0, n_c))
        self._sense = np.zeros(n_c, dtype=np.int32)

    def reset(self) -> None:
        """Forget the warm start (a new window begins)."""
        self._sense[:] = 0

    def solve(self, E: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              dd: np.ndarray | None = None,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Solve for δ (G holds any input weights); ``ok``: DAQP reported optimal."""
        H = 2.0 * (G.T @ G)
        H[np.diag_indices_from(H)] += 2.0 * self.lam
        f = 2.0 * (G.T @ E)
        hi_c, lo_c = np.ascontiguousarray(hi), np.ascontiguousarray(lo)
        x, _, exitflag, info = self._daqp.solve(H, f, self._A, hi_c, lo_c, self._sense.copy())
        if exitflag < 1 and self._sense.any():
            # a guess DAQP could not repair: from scratch, as without a warm start
            x, _, exitflag, info = self._daqp.solve(H, f, self._A, hi_c, lo_c,
                                                    np.zeros_like(self._sense))
        if exitflag < 1 or not np.all(np.isfinite(x)):
            self._sense[:] = 0
            return np.zeros_like(lo), False
        lam = np.asarray(info["lam"])
        self._sense[:] = 0
        self._sense[lam > 0] = self._ACTIVE
        self._sense[lam < 0] = self._ACTIVE | self._LOWER
        return np.clip(np.asarray(x, dtype=float), lo, hi), True


class PiqpQP:
    """The subproblem in dense form, solved by PIQP's ``DenseSolver`` (bounds only).

    Parameters
    ----------
    n_p, n_c : int
        Horizons.
    prox_weight : float
        λ (> 0).
    """

    def __init__(self, n_p: int, n_c: int, prox_weight: float):
        import piqp

        if prox_weight <= 0:
            raise ValueError("PiqpQP needs prox_weight > 0 (H must be positive definite)")
        self._piqp = piqp
        self.lam = prox_weight

    def solve(self, E: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              dd: np.ndarray | None = None,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Solve for δ (G holds any input weights); ``ok``: PIQP reported solved."""
        H = 2.0 * (G.T @ G)
        H[np.diag_indices_from(H)] += 2.0 * self.lam
        solver = self._piqp.DenseSolver()
        solver.settings.verbose = False
        solver.setup(np.asfortranarray(H), 2.0 * (G.T @ E), x_l=np.ascontiguousarray(lo),
                     x_u=np.ascontiguousarray(hi))
        status = solver.solve()
        x = np.asarray(solver.result.x, dtype=float)
        if status != self._piqp.PIQP_SOLVED or not np.all(np.isfinite(x)):
            return np.zeros_like(lo), False
        return np.clip(x, lo, hi), True


def make_qp(solver: str, n_p: int, n_c: int, prox_weight: float,
            M: np.ndarray | None = None, du_max_V: float = 0.0, n_models: int = 1,
            weighted: bool = False):
    """The subproblem back end called ``solver`` (one of :data:`SOLVERS`).

    ``M`` and ``du_max_V`` (the axis model) are needed by "clarabel" only; ``n_models``
    (friction models of a robust cost) and ``weighted`` (an input-weight block) by the
    cvxpy forms (the dense ones take any G).
    """
    if solver == "clarabel":
        if M is None:
            raise ValueError("the sparse subproblem needs the axis model M")
        return CvxpySparseQP(M, n_p, n_c, du_max_V, prox_weight, "CLARABEL", n_models,
                             weighted)
    if solver == "clarabel-condensed":
        return CvxpyQP(n_p, n_c, prox_weight, "CLARABEL",
                       n_models + (1 if weighted else 0))
    if solver == "daqp":
        return DaqpQP(n_p, n_c, prox_weight)
    if solver == "piqp":
        return PiqpQP(n_p, n_c, prox_weight)
    raise ValueError(f"unknown NMPFP solver {solver!r}; choose one of {', '.join(SOLVERS)}")

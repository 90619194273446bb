"""Sequential convex programming for one window of eq. (18).

The window problem  min_z J(z) = ‖E(z)‖²  s.t. −1 ≤ z ≤ 1  (z = ΔU_k/Δū, E in µm)
is nonlinear and only piecewise smooth: where the drive sticks, eq. (7) gives
∂d/∂u_a = 1 and the compensation has no first-order effect. Each iteration

1. linearises E around the iterate, E(z+δ) ≈ E + Gδ, with the exact tangent-linear G
   (:mod:`postproc.nmpfp.predict`);
2. solves the convex subproblem (:mod:`postproc.nmpfp.qp`) on the box of eq. (17)
   intersected with a trust region of half-width ρ (one box, no extra constraints);
3. evaluates the true nonlinear cost at a few lengths of that step (1, ½, ¼) and
   accepts the best if it achieves at least a tenth of its predicted decrease (ratio
   test), widening ρ on good full steps at the trust boundary and shrinking it to
   the accepted length, or below, otherwise.

J jumps where a sample's ω crosses Ω_ω (eq. 7 switches from stiction to sliding
friction), so the trust region can collapse on a jump: once per window the step
over the whole box is then tried at lengths 1 … 1/128 and the best taken if it
lowers J at all (the paper's NLP solver has the same problem; it is why the SCP is
compared with it on the same windows).

It stops when the predicted decrease is below ``tolerance_um2`` (µm²), when ρ has
collapsed, or after ``max_iterations`` subproblems. A cheap first-order bound skips
the subproblem altogether when no step inside the box could reduce J by the tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from postproc.config import NmpfpConfig
from postproc.nmpfp import kernels
from postproc.nmpfp.kernels import tracking_increments  # noqa: F401  (re-exported)
from postproc.nmpfp.predict import Predictor, Window


@dataclass
class WindowResult:
    """Outcome of one window solve."""

    z: np.ndarray        # (n_c,) accepted iterate, Δu_c/Δū
    cost_um2: float      # J at z
    cost0_um2: float     # J at the warm start
    iterations: int      # subproblems solved
    failed: bool         # a subproblem failed (the best accepted iterate is kept)


_ETA = 0.1                        # accept a step that achieves this share of the predicted decrease
_ALPHAS = (1.0, 0.5, 0.25)        # step lengths tried on the true cost
_ALPHAS_ESCAPE = tuple(0.5 ** i for i in range(8))
_RHO_MIN = 1e-3                   # trust radius below which the step is a jump-escape try
_MAX_ESCAPES = 1


def _decrease_bound(g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Upper bound on J − min model over the box: the quadratic term only adds."""
    return float(np.sum(np.maximum(np.maximum(-g * lo, -g * hi), 0.0)))


def best_start(pred: Predictor, x0: np.ndarray, uc0_V: float, R_mm: np.ndarray,
               Pstar_mm: np.ndarray, z_warm: np.ndarray,
               uc_target_V: np.ndarray | None,
               u_star_V: np.ndarray | None = None,
               tol_um2: float = 0.0, win: Window | None = None) -> tuple[np.ndarray, float]:
    """The start point of lowest true cost: the warm start, the closed-loop inversion
    (:func:`kernels.inverse_candidate`) or a tracking candidate.

    A candidate replaces the warm start only if it lowers J by more than ``tol_um2``:
    where the drive sticks in the model (eq. 7), u_c inside the static band changes
    nothing, every candidate costs the same, and without the margin the choice would
    fall to rounding noise (it sent u_c to d_s⁻ and back before the first motion),
    while on a real drive every volt there moves the table by pre-sliding. ``win``: the
    window's :meth:`Predictor.window`, built here when None.
    """
    if win is None:
        win = pred.window(x0, uc0_V, R_mm, Pstar_mm)
    z = np.clip(z_warm, -1.0, 1.0)
    E = win.errors(z)
    J = float(E @ E)
    J_warm = J
    if J_warm <= tol_um2:
        return z, J      # a candidate must beat J_warm - tol_um2 < 0: none can
    for us in (None, u_star_V) if u_star_V is not None else (None,):
        z_i = np.empty(pred.n_c)
        kernels.inverse_candidate(pred.M, pred.fp, R_mm, uc0_V, win.x_nominal,
                                  pred.du_max_V, z_i, us)
        E_i = win.errors(z_i)
        J_i = float(E_i @ E_i)
        if J_i < J and J_i < J_warm - tol_um2:
            z, J = z_i, J_i
    if uc_target_V is not None:
        for target in np.atleast_2d(uc_target_V):
            z_t = tracking_increments(uc0_V, target, pred.du_max_V)
            E_t = win.errors(z_t)
            J_t = float(E_t @ E_t)
            if J_t < J and J_t < J_warm - tol_um2:
                z, J = z_t, J_t
    return z, J


def solve_window(pred: Predictor, qp, cfg: NmpfpConfig, x0: np.ndarray, uc0_V: float,
                 R_mm: np.ndarray, Pstar_mm: np.ndarray, z_warm: np.ndarray,
                 G_work: np.ndarray, uc_target_V: np.ndarray | None = None,
                 u_star_V: np.ndarray | None = None) -> WindowResult:
    """Minimise eq. (18) over one window by trust-region SCP.

    Parameters
    ----------
    pred : Predictor
    qp : CvxpyQP or DaqpQP
        Subproblem back end, ``solve(E, G, lo, hi) -> (δ, ok)``.
    cfg : NmpfpConfig
    x0 : (4,) or (m, 4) ndarray
        Actual state at the window start (per friction model of ``pred``).
    uc0_V : float
        u_c(k).
    R_mm : (n_p,) ndarray
        R(k … k+n_p-1).
    Pstar_mm : (n_p,) ndarray
        P*(k+1 … k+n_p).
    z_warm : (n_c,) ndarray
        Start point, normally the previous window's solution shifted by n_apply.
    G_work : (m·n_p, n_c) ndarray
        Scratch space for the Jacobian.
    uc_target_V : (n_c,) or (m, n_c) ndarray, optional
        Sequences u_c(k+1 … k+n_c) to track at the Δū rate as further start points;
        the one of lowest true cost starts the SCP. Where the drive sticks the
        linearisation cannot see break-away (G = 0), so a start on the right side of
        it matters.
    u_star_V : (n_p,) ndarray, optional
        u*(k … k+n_p-1) of the ideal system, for the force-replay start point.

    Returns
    -------
    WindowResult
    """
    if hasattr(qp, "reset"):
        qp.reset()       # a back end's warm start (DaqpQP) lives within one window only
    win = pred.window(x0, uc0_V, R_mm, Pstar_mm)
    z, J = best_start(pred, x0, uc0_V, R_mm, Pstar_mm, z_warm, uc_target_V, u_star_V,
                      cfg.tolerance_um2, win)
    J0 = J
    if J <= cfg.tolerance_um2:
        # provably unchanged: the loop and the polish run only while J > tol (most windows
        # of a part, e.g. the shifted previous solution still meets the tolerance)
        return WindowResult(z=z, cost_um2=J, cost0_um2=J0, iterations=0, failed=False)
    dd = np.empty((pred.n_rows, 2))
    weights = win.weights
    E = win.errors(z, G_work, dd)
    rho = cfg.trust_radius
    iterations = 0
    failed = False
    tol = cfg.tolerance_um2
    escapes = 0
    while iterations < cfg.max_iterations and J > tol:
        escape = rho < _RHO_MIN
        if escape:
            # the trust region collapsed on a jump of J (eq. 7 is discontinuous at |ω| = Ω_ω):
            # try the model's step over the whole box once, at several lengths
            if escapes >= _MAX_ESCAPES:
                break
            escapes += 1
            rho = 2.0
        lo = np.maximum(-1.0, z - rho) - z
        hi = np.minimum(1.0, z + rho) - z
        if _decrease_bound(2.0 * (G_work.T @ E), lo, hi) <= tol:
            break                               # first-order: nothing to gain in the box
        delta, ok = qp.solve(E, G_work, lo, hi, dd, weights)
        iterations += 1
        if not ok:
            failed = True
            break
        GD = G_work @ delta
        E_lin = E + GD
        if J - float(E_lin @ E_lin) <= max(tol, cfg.tolerance_rel * J):
            break                               # converged: the model sees no more gain
        # line search on the true cost along the step: keep the best length
        best_J, best_a, best_pred = np.inf, 0.0, 0.0
        for a in (_ALPHAS_ESCAPE if escape else _ALPHAS):
            E_a = win.errors(z + a * delta)
            J_a = float(E_a @ E_a)
            if J_a < best_J:
                E_m = E + a * GD
                best_J, best_a, best_pred = J_a, a, J - float(E_m @ E_m)
        step = float(np.max(np.abs(delta)))
        ratio = (J - best_J) / best_pred if best_pred > 0 else -1.0
        if ratio >= _ETA or (escape and best_J < J - tol):
            z = z + best_a * delta
            J = best_J
            E = win.errors(z, G_work, dd)
            if best_a == 1.0 and ratio > 0.75 and step >= 0.99 * rho:
                rho = min(2.0, 2.0 * rho)
            elif best_a < 1.0 or escape:
                rho = max(best_a * step, _RHO_MIN)
        else:
            rho = 0.5 * _ALPHAS[-1] * step
    if cfg.polish_iterations > 0 and J > tol:
        z, J = _polish(win, cfg.polish_iterations, z, J, G_work)
    return WindowResult(z=z, cost_um2=J, cost0_um2=J0, iterations=iterations, failed=failed)


def _polish(win, maxiter, z, J, G_work):
    """A few bound-constrained quasi-Newton (L-BFGS-B) iterations on the true cost.

    Its line search on J takes steps of the length BFGS curvature suggests, which can
    cross the jumps of J (eq. 7 at |ω| = Ω_ω) where the trust region stalls. Kept only
    if it lowers J.
    """
    import scipy.optimize as so

    def fun(zz):
        E = win.errors(zz, G_work)
        return float(E @ E), 2.0 * (G_work.T @ E)

    res = so.minimize(fun, z, jac=True, method="L-BFGS-B", bounds=_BOUNDS(z.shape[0]),
                      options={"maxiter": maxiter})
    z_new = np.clip(res.x, -1.0, 1.0)
    E = win.errors(z_new)
    J_new = float(E @ E)
    return (z_new, J_new) if J_new < J else (z, J)


def _BOUNDS(n: int):
    import scipy.optimize as so

    return so.Bounds(-np.ones(n), np.ones(n))

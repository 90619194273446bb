"""The NMPFP optimiser (Section 3) on the feed-drive model of :mod:`postproc.drive`.

    model.py      re-exports postproc.drive.model for callers that still import it here
    kernels.py    hot loops: window rollout with the exact tangent-linear Jacobian;
                  closed-loop inversion and rate-limited tracking start points
    predict.py    eqs. (10), (12)-(16): e_d over a window and G = ∂E/∂z (z = Δu_c/Δū, µm)
    qp.py         the convex subproblem: dense DAQP (default) / PIQP, and cvxpy +
                  Clarabel (sparse, DPP: the reference) and condensed cvxpy
    scp.py        eq. (18) per window: trust-region SCP with a line search on the true cost
    nlp.py        eq. (18) per window, the paper's way: scipy trust-constr (reference)
    compensate.py whole trajectories: receding horizon (n_apply samples per window),
                  chunks at long rests, axes and chunks over a concurrent.futures.Executor
"""

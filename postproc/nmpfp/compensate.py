"""NMPFP for whole trajectories: receding horizon over windows, chunks, axes.

    Reference ──split per axis at long rests──> chunks ──Executor──> u_c per chunk
      per chunk: for k = start, start+n_apply, …:  solve window (SCP or NLP),
                 apply the first n_apply increments to the friction model, shift
    u_c (N, 3) ──nominal model──> predicted errors with / without compensation

Axes are independent (one model each). Where an axis' reference is still for at
least ``rest_samples`` samples and then moves again, its windows before and after
do not interact through the horizon, so the axis is cut there, n_p samples before
the motion resumes; the previous chunk's u_c is ramped back to zero at the Δū rate
inside its rest.

**Where a chunk starts** (``nmpfp.start_scenarios``, :func:`start_scenarios`). The model's
own state at the end of a rest comes from eq. (7)'s rigid stick: a position error of
0.5 µm left at the stop winds the integrator up for seconds (to 0.6-0.8 V on pocket.nc,
the break-away level), and a start planned from that state pushes a real drive, whose
table creeps (pre-sliding) and whose integrator drains, far past its break-away. So a
chunk's start may instead be planned from plausible drive states: the drive settled on
the reference with its integrator holding a share h of the friction it held at the stop
(h = 0: nothing), the cost averaging over them for the first
``SCENARIO_SPAN_HORIZONS`` horizons. ``("model",)`` is the model's state alone: each
axis' chunks are solved in order (the axes side by side), each from the model's state
at its cut under the u_c before it, or from rest on the reference where that state is
settled (stiction can leave the drive stuck off the reference with the integrator
holding friction); workers the axes leave idle solve later chunks from rest ahead of
time, kept where their start turns out settled. Settled scenarios whose held share
is 0 (or Coulomb levels) depend on the reference only: every chunk is solved once, in
parallel, and the predicted errors take each rest to end in that state too (each chunk
simulated from it). The chunking and the checks depend on the reference only, so
results do not depend on ``jobs`` or on the executor.
Otherwise the reported errors come from simulating the whole trajectory with the
whole u_c, never from the chunks' own predictions.

Every window starts from the best, on the true cost, of the shifted previous solution
and a few feasible start points (rate-limited tracking of the exact inverse along
the ideal motion, constant break-away levels, closed-loop friction inversion). A
window whose subproblem fails keeps its best accepted iterate (at worst that start
point); failures are counted in ``stats``.

With ``nmpfp.friction_scales`` of more than one factor the cost averages several
friction models (:mod:`postproc.nmpfp.predict`); every chunk then carries one actual
state per model, and a chunk is re-solved unless all of them are settled.

The subproblems are 100 × 100: run with ``OPENBLAS_NUM_THREADS=1`` (BLAS threads
only contend, up to 4× slower on a loaded machine).
"""

from __future__ import annotations

import concurrent.futures as cf
import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from postproc.canon import Compensation, Reference
from postproc.errors import SolverError
from postproc.config import Machine, NmpfpConfig
from postproc.drive import step
from postproc.drive.friction import sticking, stribeck_scalar
from postproc.drive.model import (AxisModel, initial_state, machine_models, simulate_axis,
                                  simulate_axis_position)
from postproc.nmpfp.predict import Predictor, cost_models
from postproc.nmpfp.qp import DEFAULT_SOLVER, SOLVERS, make_qp

#: ``solver`` values: the SCP back ends, and the paper-faithful NLP reference.
NLP_SOLVER = "trust-constr"
ALL_SOLVERS = SOLVERS + (NLP_SOLVER,)


@dataclass(frozen=True)
class ChunkResult:
    """What one (axis, chunk) task returns; all arrays per window unless noted."""

    axis: int
    start: int
    u_c_V: np.ndarray          # (L,) compensation over the chunk
    iterations: np.ndarray     # (W,) subproblems per window
    latency_s: np.ndarray      # (W,) wall time per window
    cpu_s: np.ndarray          # (W,) CPU time of the solving thread per window (load-independent)
    cost0_um2: np.ndarray      # (W,) J at the warm start
    cost_um2: np.ndarray       # (W,) J at the accepted iterate
    failed: np.ndarray         # (W,) bool
    ramp_samples: int          # samples of the end-of-chunk ramp to u_c = 0


def split_at_rests(R_mm: np.ndarray, cfg: NmpfpConfig) -> list[tuple[int, int]]:
    """Chunks [start, end) of one axis' reference, cut inside long rests.

    Parameters
    ----------
    R_mm : (N,) ndarray
    cfg : NmpfpConfig
        ``rest_samples`` and ``n_p``.

    Returns
    -------
    list of (start, end)
        Consecutive, covering 0 … N.
    """
    n = R_mm.shape[0]
    moving = np.abs(np.diff(R_mm)) > 0.0     # moving[i]: R changes between i and i+1
    cuts = []
    idx = np.flatnonzero(moving)
    # rests are the gaps between consecutive moving samples
    for a, b in zip(idx[:-1], idx[1:]):
        # still from a+1 to b (R[a+1] == … == R[b]), motion resumes after b
        if b - a >= cfg.rest_samples:
            cuts.append(int(b - cfg.n_p))
    bounds = [0] + cuts + [n]
    return [(s, e) for s, e in zip(bounds[:-1], bounds[1:]) if e > s]


_QP_CACHE: dict = {}


def _qp_for(solver: str, cfg: NmpfpConfig, M: np.ndarray, m: int | None = None):
    """One subproblem per thread, axis and configuration (cvxpy compiles it once).

    Per thread, not per process: a subproblem holds its parameter values while it is
    solved, and a threaded executor (a Dask worker's threads) would otherwise race on it.
    ``m``: the models of the cost (the friction scales by default; times the start
    scenarios of a chunk that starts from them).
    """
    m = len(cfg.friction_scales) if m is None else m
    weighted = cfg.input_weight > 0 or cfg.rest_weight > 0
    key = (threading.get_ident(), solver, cfg.n_p, cfg.n_c, cfg.prox_weight, cfg.du_max_V, m,
           weighted, M.tobytes())
    if key not in _QP_CACHE:
        _QP_CACHE[key] = make_qp(solver, cfg.n_p, cfg.n_c, cfg.prox_weight, M, cfg.du_max_V, m,
                                 weighted)
    return _QP_CACHE[key]


def ramp_to_zero(uc_V: np.ndarray, du_max_V: float) -> int:
    """Replace the tail of ``uc_V`` in place by the shortest Δū-rate ramp ending at 0.

    Returns the number of samples changed (0 if it already ends at 0, -1 if no ramp fits).
    """
    L = uc_V.shape[0]
    if uc_V[-1] == 0.0:
        return 0
    for r in range(1, L):
        v = uc_V[L - r - 1]
        if abs(v) <= r * du_max_V:
            uc_V[L - r:] = v * (1.0 - np.arange(1, r + 1) / r)
            return r
    return -1


def feedforward_target(model: AxisModel, omega_rad_s: np.ndarray, u_V: np.ndarray,
                       eps_V: float = 1e-3) -> np.ndarray:
    """The compensation that would make the friction model follow the ideal one exactly.

    Along the ideal motion (eq. 9) the drive sees d(ω*) of eq. (7) while sliding, so
    u_c = d(ω*) cancels it; inside the zero-velocity band it must break away in the
    direction of the ideal force u*, so u_c = d_s⁺ or d_s⁻ (held while |u*| < eps).

    Parameters
    ----------
    model : AxisModel
    omega_rad_s, u_V : (L,) ndarray
        ω*(k) and u*(k) of the ideal system.
    eps_V : float

    Returns
    -------
    (L,) ndarray, V
    """
    p = model.friction
    fp = model.friction_tuple
    out = np.empty_like(omega_rad_s)
    prev = 0.0
    for k in range(omega_rad_s.shape[0]):
        w = omega_rad_s[k]
        if not sticking(w, fp):
            prev = stribeck_scalar(w, 0.0, fp)
        elif u_V[k] > eps_V:
            prev = p.ds_pos_V
        elif u_V[k] < -eps_V:
            prev = p.ds_neg_V
        out[k] = prev
    return out


def solve_chunk(model: AxisModel, cfg: NmpfpConfig, R_mm: np.ndarray, solver: str,
                axis: int = 0, start: int = 0, ramp_end: bool = False,
                x0: np.ndarray | None = None,
                target_offset_mm: np.ndarray | None = None) -> ChunkResult:
    """Receding-horizon NMPFP over one chunk of one axis, starting at rest on R(0).

    Parameters
    ----------
    model : AxisModel
    cfg : NmpfpConfig
    R_mm : (L,) ndarray
        The chunk's reference.
    solver : str
        "clarabel", "daqp" or "piqp" (SCP), or "trust-constr" (NLP reference).
    axis, start : int
        Carried into the result to place it.
    ramp_end : bool
        Bring u_c back to zero at the chunk's end (another chunk follows).
    x0 : (4,) or (m, 4) or (k·m, 4) ndarray, optional
        Actual state [P, ω, q(-1), R(-1)] at the chunk's start (u_c = 0 there), one row
        per friction model of ``cfg.friction_scales``, or one such block per start
        scenario (:func:`start_scenarios`; the cost then averages over all k·m); at rest on
        R(0) by default. The ideal system (9) is always taken at rest on R(0).
    target_offset_mm : (L,) ndarray, optional
        o(k), added to the cost's residual: the windows minimise ‖1e3·(P − P* + o)‖², i.e.
        drive the model towards P* − o (e.g. o = a measured run's P_meas − P_model, the
        error the model does not see; :mod:`postproc.refine`). The controller's
        reference R is unchanged. None: o = 0, eq. (14).

    Returns
    -------
    ChunkResult
    """
    n_p, n_c, n_a = cfg.n_p, cfg.n_c, cfg.n_apply
    L = R_mm.shape[0]
    base = Predictor.from_model(model, cfg)
    pred = base
    n_scen = 1
    if x0 is not None and np.ndim(x0) == 2 and np.shape(x0)[0] > base.n_models:
        n_scen = np.shape(x0)[0] // base.n_models
        i_nom = _nominal_scenario(cfg.start_scenarios)
        pred = base.with_start_scenarios(n_scen, i_nom)
    if solver == NLP_SOLVER:
        from postproc.nmpfp.nlp import solve_window_nlp as solve
        qp = None
    else:
        from postproc.nmpfp.scp import solve_window as solve
        qp = _qp_for(solver, cfg, pred.M, pred.n_models)
    # R held after the chunk's end so that every horizon is defined
    R_pad = np.concatenate([R_mm, np.full(n_p + n_a, R_mm[-1])])
    x_start = initial_state(R_mm[0])
    Pstar, w_star, u_star = step.simulate(model.packed, None, R_pad, np.zeros_like(R_pad),
                                          x_start)[:3]                      # eq. (9)
    if target_offset_mm is not None:
        # the cost's target P* − o, held after the chunk's end like R
        o = np.asarray(target_offset_mm, dtype=float)
        if o.shape != (L,):
            raise ValueError(f"target_offset_mm has shape {o.shape}, expected ({L},)")
        Pstar = Pstar - np.concatenate([o, np.full(n_p + n_a, o[-1])])
    # second start point for every window: rate-limited tracking of the exact inverse
    uc_ff = np.concatenate([feedforward_target(model, w_star, u_star), np.zeros(n_c + 1)])
    # and constant levels: break away (or brake) either way, or release
    fr = model.friction
    targets = np.empty((4, n_c))
    targets[1:] = np.array([fr.ds_pos_V, fr.ds_neg_V, 0.0])[:, None]
    uc = np.zeros(L + n_a)
    n_win = -(-L // n_a)
    iterations = np.zeros(n_win, dtype=np.int64)
    latency = np.zeros(n_win)
    cpu = np.zeros(n_win)
    cost0 = np.zeros(n_win)
    cost = np.zeros(n_win)
    failed = np.zeros(n_win, dtype=bool)
    G = np.zeros((pred.n_rows, n_c))
    # one state per friction model of the cost (they stick and slip at different times)
    x = pred.states(x_start if x0 is None else np.array(x0, dtype=float)).copy()
    x_next = np.empty_like(x)
    z = np.zeros(n_c)
    for w, k in enumerate(range(0, L, n_a)):
        t0 = time.perf_counter()
        c0 = time.thread_time()
        targets[0] = uc_ff[k + 1:k + n_c + 1]
        if qp is None:
            res = solve(pred, cfg, x, uc[k], R_pad[k:k + n_p], Pstar[k + 1:k + n_p + 1], z,
                        targets, u_star[k:k + n_p])
        else:
            res = solve(pred, qp, cfg, x, uc[k], R_pad[k:k + n_p], Pstar[k + 1:k + n_p + 1], z,
                        G, targets, u_star[k:k + n_p])
        latency[w] = time.perf_counter() - t0
        cpu[w] = time.thread_time() - c0
        iterations[w], cost0[w], cost[w], failed[w] = (res.iterations, res.cost0_um2,
                                                       res.cost_um2, res.failed)
        du = res.z[:n_a] * cfg.du_max_V
        uc[k + 1:k + n_a + 1] = uc[k] + np.cumsum(du)                       # eq. (15)
        pred.advance(x, float(uc[k]), R_pad[k:k + n_a], du, x_next)
        x, x_next = x_next, x
        # warm start: shift by n_apply, hold u_c (Δu_c = 0) beyond the old horizon
        z = np.concatenate([res.z[n_a:], np.zeros(n_a)])
        if n_scen > 1 and k + n_a >= SCENARIO_SPAN_HORIZONS * n_p:
            # the start is over: the rest of the chunk follows the nominal scenario alone,
            # or the scenarios' different stuck states would have u_c nudge them at the
            # next rest (each a position error the model cannot otherwise remove)
            m = base.n_models
            x = x[i_nom * m:(i_nom + 1) * m].copy()
            x_next = np.empty_like(x)
            pred, n_scen = base, 1
            if qp is not None:
                qp = _qp_for(solver, cfg, pred.M, pred.n_models)
            G = np.zeros((pred.n_rows, n_c))
    uc = uc[:L]
    ramp = ramp_to_zero(uc, cfg.du_max_V) if ramp_end else 0
    if ramp < 0:
        raise SolverError(f"axis {axis}: chunk at sample {start} is too short to bring "
                          f"u_c = {uc[-1]:.4g} V back to zero at the Δū rate")
    return ChunkResult(axis=axis, start=start, u_c_V=uc, iterations=iterations,
                       latency_s=latency, cpu_s=cpu, cost0_um2=cost0, cost_um2=cost, failed=failed,
                       ramp_samples=ramp)


#: The start scenarios of a chunk are kept for its first this many prediction horizons (the
#: chunk starts one horizon before the motion resumes): the errors of a start after a rest
#: peak 25-65 ms into the motion.
SCENARIO_SPAN_HORIZONS = 3


def _task(args) -> ChunkResult:
    model, cfg, R, solver, axis, start, ramp_end, x0, offset = args
    return solve_chunk(model, cfg, R, solver, axis, start, ramp_end, x0, offset)


#: A chunk may start from the rest state only if the actual state there is this close to
#: it (mm, rad/s, V): a drive stuck off the reference, or an integrator holding
#: friction, carries into the next motion (stiction, eq. 7).
SETTLED_TOL = (1e-6, 1e-6, 1e-6)


def _last_move(R_mm: np.ndarray, s: int, lo: int = 0) -> int | None:
    """k of the axis' last motion before sample ``s`` (R(k+1) ≠ R(k), k + 1 < s); None if none.
    ``lo``: look from there first (the whole of R[:s] only if R[lo:s] is still)."""
    moved = np.flatnonzero(np.diff(R_mm[lo:s]) != 0.0)
    if moved.size:
        return int(moved[-1]) + lo
    return _last_move(R_mm, s) if lo > 0 else None


def _start_state(model: AxisModel, R_mm: np.ndarray, u_c_V: np.ndarray, s: int,
                 x0: np.ndarray | None = None,
                 since: tuple[int, np.ndarray] | None = None) -> tuple[np.ndarray, float]:
    """The actual state [P, ω, q(s-1), R(s-1)] at sample s under u_c (whole-run simulation
    from ``x0``, at rest on R(0) by default), and the friction d (V) the drive held when it
    stuck after the axis' last motion before s (eq. 7's stick: the applied u_a, u_c included).

    ``since`` = (s0, x(s0)), this function's state at an earlier sample s0 under the same
    u_c: the simulation continues from there, the same steps on the same numbers (a chain
    of chunks would otherwise simulate from sample 0 at every cut). Used only where the
    last motion before s is after s0 and the model has no pre-sliding state.
    """
    last = _last_move(R_mm, s, 0 if since is None else since[0])
    stop = last + 1 if last is not None else 0
    off = 0
    if since is not None and since[1].shape[0] == 4 and last is not None and last >= since[0] \
            and model.friction.presliding_um == 0.0:
        off = since[0]
        x0 = since[1]
    r = simulate_axis(model, R_mm[off:s + 1], u_c_V[off:s + 1], x0=x0)
    e = s - off                                # sample s in r; the stop is stop - off
    stuck = np.flatnonzero(np.abs(r.omega_rad_s[stop - off:e]) <= model.friction.omega_zero_rad_s)
    held = float(r.friction_V[stop - off + stuck[0]]) if stuck.size else float(r.friction_V[e - 1])
    x = [r.position_mm[e], r.omega_rad_s[e], r.q_V[e - 1], R_mm[s - 1]]
    if r.bristle_mm is not None:
        x.append(r.bristle_mm[e - 1])          # pre-sliding: the bristle z(s)
    return np.array(x), held


def _rest_states(model: AxisModel, cfg: NmpfpConfig, R_mm: np.ndarray, u_c_V: np.ndarray,
                 s: int, x0: np.ndarray | None = None,
                 since: tuple[int, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_start_state` of every friction model of the cost
    (:func:`postproc.nmpfp.predict.cost_models`), (m, 4) (or (m, 5) with pre-sliding) and
    (m,); ``x0``: (m, 4) states at sample 0, at rest by default; ``since``: (s0, this
    function's states at s0), to continue from."""
    rows = cost_models(model, cfg, rest=True)[0]
    out = [_start_state(mi, R_mm, u_c_V, s, None if x0 is None else x0[i],
                        None if since is None else (since[0], since[1][i]))
           for i, mi in enumerate(rows)]
    width = max(o[0].shape[0] for o in out)
    x = np.zeros((len(out), width))          # a rigid row of a pre-sliding cost: z unused
    for i, o in enumerate(out):
        x[i, :o[0].shape[0]] = o[0]
    return x, np.array([o[1] for o in out])


def start_states(model: AxisModel, cfg: NmpfpConfig, R_mm: np.ndarray, u_c_V: np.ndarray,
                 s: int, x0: np.ndarray | None = None) -> np.ndarray:
    """The drive's actual state at sample ``s`` under ``u_c_V``, per friction model.

    Parameters
    ----------
    model : AxisModel
    cfg : NmpfpConfig
        The cost's friction models (:func:`postproc.nmpfp.predict.cost_models`).
    R_mm : (N,) ndarray
        The axis' reference, mm.
    u_c_V : (N,) ndarray
        The compensation applied so far, V.
    s : int
        The sample whose state is wanted (e.g. a stream segment's first).
    x0 : (m, 4) ndarray, optional
        States at sample 0; at rest on R(0) by default.

    Returns
    -------
    (m, 4) ndarray, (m, 5) with pre-sliding
        [P, ω, q(s-1), R(s-1)] (and the bristle) of each friction model
        (:func:`_rest_states`): the axis' entry of the ``x0`` that :func:`compensate`
        takes for a reference starting at ``s``.
    """
    return _rest_states(model, cfg, R_mm, u_c_V, s, x0)[0]


def start_scenarios(x: np.ndarray | None, R_mm: np.ndarray, s: int, model: AxisModel,
                    cfg: NmpfpConfig, held_V: np.ndarray | None = None) -> np.ndarray:
    """Plausible states of the drive where it starts again after a long rest (a chunk start).

    The model's own rest state comes from eq. (7)'s rigid stick: whatever the integrator
    holds when the axis sticks it keeps for the whole rest, and a position error left at
    the stop winds it up. A real drive creeps under that load (pre-sliding) and hunts under
    quantization, so its integrator ends elsewhere: between holding part of the friction of
    its last motion and nothing. Each entry of ``cfg.start_scenarios`` is one state:

    * ``"model"``: ``x``, the model's own;
    * h: settled on the reference, [R(s-1), 0, h·d_h, R(s-1)], d_h the friction held at
      the last stop: ``held_V`` when given (the model's d when it stuck, u_c included:
      ``nmpfp.start_held: stop``), else the Coulomb level of eq. (7) in the direction of
      the axis' last motion before s (``coulomb``), of each friction model.

    Parameters
    ----------
    x : (m, 4) ndarray or None
        The model's states [P, ω, q(s-1), R(s-1)], one per friction model (needed only
        with a ``"model"`` entry).
    R_mm : (N,) ndarray
        The axis' whole reference.
    s : int
        The chunk's first sample.
    model : AxisModel
    cfg : NmpfpConfig
    held_V : (m,) ndarray, optional
        The friction each model held when it stuck at the last stop (:func:`_rest_states`).

    Returns
    -------
    (k·m, 4) ndarray
        Entry after entry, each an (m, 4) block.
    """
    pred = Predictor.from_model(model, cfg)
    fps = pred.fps
    if held_V is not None:
        dc = np.asarray(held_V, dtype=float)
    else:
        i = _last_move(R_mm, s)
        last = float(np.sign(R_mm[i + 1] - R_mm[i])) if i is not None else 0.0
        dc = np.where(last > 0, fps[:, 2], np.where(last < 0, fps[:, 3], 0.0))     # eq. (7)
    blocks = []
    for e in cfg.start_scenarios:
        if e == "model":
            blocks.append(np.atleast_2d(np.asarray(x, dtype=float)))
        else:
            b = np.zeros((fps.shape[0], 4))
            b[:, 0] = b[:, 3] = R_mm[s - 1]
            b[:, 2] = e * dc
            blocks.append(pred.states(b))     # with pre-sliding, the bristle holding q
    return np.concatenate(blocks)


def _nominal_scenario(entries: tuple) -> int:
    """The scenario whose state the predictor calls nominal: the model's own, else the first."""
    return entries.index("model") if "model" in entries else 0


def _settled(x: np.ndarray, R_s: float) -> bool:
    return (abs(x[0] - R_s) <= SETTLED_TOL[0] and abs(x[1]) <= SETTLED_TOL[1]
            and abs(x[2]) <= SETTLED_TOL[2])


def _run_independent(tasks: list, executor: cf.Executor | None,
                     progress: Callable[[int, int], None] | None,
                     on_idle: Callable[[], None] | None = None) -> list[ChunkResult]:
    """Solve chunks whose start states are all known up front, on ``executor`` (in this
    process when None); the results in the tasks' order. ``on_idle`` is called once all
    are queued."""
    if executor is None:
        results = []
        for i, t in enumerate(tasks):
            results.append(_task(t))
            if progress is not None:
                progress(i + 1, len(tasks))
        return results
    # the longest chunks first, so that no long one is left to run alone at the end; the
    # results go back in the tasks' order (nothing depends on the workers)
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i][2].shape[0])
    futures = [None] * len(tasks)
    try:
        for i in order:
            futures[i] = executor.submit(_task, tasks[i])
        if on_idle is not None:
            on_idle()
        for i, _ in enumerate(cf.as_completed(futures)):
            if progress is not None:
                progress(i + 1, len(tasks))
        return [f.result() for f in futures]
    except BaseException:
        for f in futures:
            if f is not None:
                f.cancel()
        raise


def _run_chains(tasks: list, models, cfg: NmpfpConfig, R: np.ndarray, x0, executor,
                jobs: int, progress, on_idle=None) -> tuple[list[ChunkResult], int]:
    """Solve every axis' chunks in order, each from the actual state the u_c before it
    leaves at its start; the results in the tasks' order, and how many chunks started
    from a state other than rest.

    A chunk's start state needs only its own axis' u_c before it, so the axes' chains
    run side by side, one chunk in flight each. With ``nmpfp.start_scenarios: [model]`` a
    chunk whose model state turns out settled is the chunk solved from rest: when the
    chains leave workers idle (fewer chains than ``jobs``), such from-rest solves of later
    chunks are started ahead and used if their start turns out settled. Which solve a
    chunk gets depends on the states only, so the results do not depend on the workers.
    ``on_idle`` is called once, the first time a worker has nothing of the optimiser's to do.
    """
    scen = cfg.start_scenarios
    n_ax = len(models)
    results: list[ChunkResult | None] = [None] * len(tasks)
    u_c = np.zeros((R.shape[0], n_ax))
    chains = [[i for i, t in enumerate(tasks) if t[4] == j] for j in range(n_ax)]
    head = [0] * n_ax           # each chain's next chunk
    since: list[tuple[int, np.ndarray] | None] = [None] * n_ax   # the last cut's states
    resolved = 0
    done = 0

    def decide(i: int) -> tuple | None:
        """The task chunk i is solved by, or None if it is the one from rest."""
        m, _, _, _, j, s, _, _, _ = tasks[i]
        if s == 0:
            return tasks[i]
        x, held = _rest_states(m, cfg, R[:, j], u_c[:, j], s, None if x0 is None else x0[j],
                               since[j])
        since[j] = (s, x)
        if scen != ("model",):
            x = start_scenarios(x, R[:, j], s, m, cfg,
                                held if cfg.start_held == "stop" else None)
        elif all(_settled(xi, R[s, j]) for xi in x):
            return None
        return tasks[i][:7] + (x,) + tasks[i][8:]

    def finish(i: int, r: ChunkResult) -> None:
        nonlocal done
        results[i] = r
        u_c[r.start:r.start + r.u_c_V.shape[0], r.axis] = r.u_c_V
        done += 1
        if progress is not None:
            progress(done, len(tasks))

    if executor is None:
        for j in range(n_ax):
            for i in chains[j]:
                t = decide(i)
                resolved += t is not None and tasks[i][5] > 0
                finish(i, _task(tasks[i] if t is None else t))
        return results, resolved

    inflight: dict[cf.Future, int] = {}       # each chain's chunk being solved -> task index
    early: dict[int, cf.Future] = {}          # task index -> its from-rest solve, started early
    try:
        while done < len(tasks):
            running = {tasks[i][4] for i in inflight.values()}
            for j in range(n_ax):
                if head[j] == len(chains[j]) or j in running:
                    continue
                i = chains[j][head[j]]
                t = decide(i)
                f = early.pop(i, None)
                if t is not None:
                    resolved += tasks[i][5] > 0
                    if f is not None:
                        f.cancel()          # its start was not settled after all
                    f = executor.submit(_task, t)
                elif f is None:
                    f = executor.submit(_task, tasks[i])
                inflight[f] = i
            if scen == ("model",):
                # workers the chains leave idle solve later chunks from rest, nearest first
                busy = len(inflight) + sum(not f.done() for f in early.values())
                if busy < jobs:
                    later = sorted((k - head[j], i) for j in range(n_ax)
                                   for k, i in enumerate(chains[j])
                                   if k > head[j] and i not in early)
                    ahead = later[:jobs - busy]
                    for _, i in ahead:
                        early[i] = executor.submit(_task, tasks[i])
                    busy += len(ahead)
            else:
                busy = len(inflight)
            if busy < jobs and on_idle is not None:
                on_idle()
                on_idle = None
            waiting = list(inflight) + [f for f in early.values() if not f.done()]
            finished, _ = cf.wait(waiting, return_when=cf.FIRST_COMPLETED)
            for f in finished:
                i = inflight.pop(f, None)
                if i is not None:
                    finish(i, f.result())
                    head[tasks[i][4]] += 1
    except BaseException:
        for f in list(inflight) + list(early.values()):
            f.cancel()
        raise
    for f in early.values():
        f.cancel()
    return results, resolved


#: Whether this process has the optimiser's compiled kernels (:func:`load_kernels`); forked
#: workers inherit it with them.
_KERNELS_LOADED = [False]


def load_kernels(model: AxisModel, cfg: NmpfpConfig, solver: str = DEFAULT_SOLVER) -> None:
    """Load the optimiser's compiled kernels into this process, once: by solving a short
    made-up chunk (a 2 mm move at 20 mm/s and a rest) with ``model`` and ``cfg``.

    A local pool forks its workers at its first task: made before, they start with the
    kernels, where each would otherwise load numba's cache itself (about 0.25 s a worker,
    while this process loads them again for the nominal predictions). The chunk's result is
    not used.
    """
    if _KERNELS_LOADED[0]:
        return
    n = cfg.n_p + cfg.n_apply
    R_mm = np.concatenate([np.zeros(n), np.linspace(0.0, 2.0, 101), np.full(2 * n, 2.0)])
    solve_chunk(model, cfg, R_mm, solver, ramp_end=True)
    _KERNELS_LOADED[0] = True


def compensate(reference: Reference, machine: Machine, *,
               executor: cf.Executor | None = None, jobs: int = 1, solver: str = DEFAULT_SOLVER,
               progress: Callable[[int, int], None] | None = None,
               on_idle: Callable[[], None] | None = None,
               x0: np.ndarray | None = None,
               target_offset_mm: np.ndarray | None = None) -> Compensation:
    """NMPFP friction pre-compensation of a whole reference, eqs. (11)-(18).

    Parameters
    ----------
    reference : Reference
        R(k), (N, 3) mm.
    machine : Machine
        Axis models (Table 1) and ``machine.nmpfp`` settings.
    executor : concurrent.futures.Executor, optional
        Runs the (axis, chunk) tasks; when None, a process pool of ``jobs`` workers
        (``jobs`` = 1: in this process).
    jobs : int
        Worker count for the default executor.
    solver : str
        "daqp" (the default, :data:`~postproc.nmpfp.qp.DEFAULT_SOLVER`) / "piqp" (SCP, the
        subproblem in dense form), "clarabel" (SCP, the subproblem as written in cvxpy,
        solved by Clarabel: the reference) or "trust-constr" (the paper-faithful NLP
        reference, slow).
    progress : callable(done, total), optional
        Called as tasks complete.
    on_idle : callable(), optional
        Called once, when the optimiser first leaves one of the executor's workers idle
        (e.g. to queue other work there); never without an executor.
    x0 : (3, m, 4) ndarray or a sequence of 3 (m, 4 or 5) arrays, optional
        Actual state [P, ω, q(-1), R(-1)] of each axis at sample 0 (u_c = 0 there), one
        row per friction model of ``nmpfp.friction_scales`` (e.g. a drive not yet settled
        from earlier motion, :func:`start_states`); at rest on R(0) by default.
    target_offset_mm : (N, 3) ndarray, optional
        Offset o added to the cost's residual, per axis (:func:`solve_chunk`); the
        reported errors stay those of the nominal model. None: eq. (14).

    Returns
    -------
    Compensation
        ``u_c_V`` (N, 3) and the predicted tracking errors R − P (µm) of the nominal
        model without and with it (both from ``x0``); ``stats`` holds per-axis solver
        statistics.
    """
    if solver not in ALL_SOLVERS:
        raise ValueError(f"unknown NMPFP solver {solver!r}; choose one of "
                         f"{', '.join(ALL_SOLVERS)}")
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    cfg = machine.nmpfp
    models = machine_models(machine)
    if solver == "clarabel" and any(Predictor.from_model(m, cfg).state_width > 4
                                    for m in models):
        # its banded tangent-linear constraints carry the rigid stick only
        raise ValueError("the clarabel subproblem has no pre-sliding state; with "
                         "friction.presliding_um or nmpfp.presliding_scenarios_um use "
                         f"{', '.join(x for x in SOLVERS if x != 'clarabel')}")
    R = np.asarray(reference.position_mm, dtype=float)
    n = R.shape[0]
    if target_offset_mm is not None and np.shape(target_offset_mm) != (n, 3):
        raise ValueError(f"target_offset_mm has shape {np.shape(target_offset_mm)}, "
                         f"expected ({n}, 3)")
    scen = cfg.start_scenarios
    # settled scenarios depend on the reference only: known before any chunk is solved
    ahead = scen != ("model",) and "model" not in scen and (
        cfg.start_held == "coulomb" or all(e == 0.0 for e in scen))
    tasks = []
    for j, m in enumerate(models):
        for s, e in split_at_rests(R[:, j], cfg):
            # every chunk ends on u_c = 0, the last one too: a controller's table stops
            # there, and a jump to zero would step the drive by more than Δū
            if s == 0:
                xs = None if x0 is None else np.asarray(x0[j], dtype=float)
            else:
                xs = start_scenarios(None, R[:, j], s, m, cfg) if ahead else None
            tasks.append((m, cfg, R[s:e, j].copy(), solver, j, s, True, xs,
                          None if target_offset_mm is None
                          else np.asarray(target_offset_mm, dtype=float)[s:e, j].copy()))
    t0 = time.perf_counter()
    own = None
    if executor is None and jobs > 1:
        own = executor = cf.ProcessPoolExecutor(max_workers=jobs)
    if isinstance(executor, cf.ProcessPoolExecutor):
        load_kernels(models[0], cfg, solver)
    try:
        if ahead:
            results = _run_independent(tasks, executor, progress, on_idle)
            resolved = 0
        else:
            results, resolved = _run_chains(tasks, models, cfg, R, x0, executor, jobs,
                                            progress, on_idle)
    finally:
        if own is not None:
            # on an interruption (Ctrl-C, SIGTERM) the queued chunks are dropped, not solved
            own.shutdown(cancel_futures=True)
    wall = time.perf_counter() - t0
    # what is left of the chunks is their statistics: their references are R's, and each
    # one's u_c goes into u_c as it is dropped (an hour at 1 kHz: 89 MB an (N, 3) table)
    tasks = [t[:2] + (None,) + t[3:8] + (None,) for t in tasks]
    u_c = np.zeros((n, 3))
    for i, r in enumerate(results):
        u_c[r.start:r.start + r.u_c_V.shape[0], r.axis] = r.u_c_V
        results[i] = replace(r, u_c_V=np.empty(0))
    r = None
    err_none = np.empty((n, 3))
    err_comp = np.empty((n, 3))
    ed_none = np.empty(3)               # max |P − P_ideal| per axis, µm
    ed_comp = np.empty(3)
    for j, m in enumerate(models):
        pred = Predictor.from_model(m, cfg)
        xn = None if x0 is None else x0[j][pred.nominal]
        Rj = np.ascontiguousarray(R[:, j])
        # positions only (simulate_axis_position): an hour's (N,) arrays are 30 MB each
        ideal = simulate_axis_position(m, Rj, friction=False)
        if ahead:
            # the plan takes every long rest to end in the nominal scenario's state (the
            # rigid stick's wound-up integrator is not what a creeping drive keeps): the
            # prediction takes it too, each chunk simulated from that state
            nom = _nominal_scenario(scen) * pred.n_models + pred.nominal
            starts = [(s, e, xn if s == 0 else t[7][nom]) for (s, e), t in
                      zip(split_at_rests(R[:, j], cfg), [t for t in tasks if t[4] == j])]
        # one prediction at a time, reduced at once, in place
        for err, ed, u in ((err_none, ed_none, None), (err_comp, ed_comp, u_c[:, j])):
            u = None if u is None else np.ascontiguousarray(u)
            if ahead:
                p = np.empty(n)
                for s, e, xs in starts:
                    simulate_axis_position(m, Rj[s:e], None if u is None else u[s:e], x0=xs,
                                           out=p[s:e])
            else:
                p = simulate_axis_position(m, Rj, u, x0=xn)
            del u
            e_j = err[:, j]
            np.subtract(Rj, p, out=e_j)
            e_j *= 1e3
            np.subtract(p, ideal, out=p)
            p *= 1e3
            ed[j] = np.max(np.abs(p, out=p))
            del p, e_j
        del ideal, Rj
    if not np.all(np.isfinite(u_c)) or not np.all(np.isfinite(err_comp)):
        raise SolverError("NMPFP produced a non-finite compensation")  # never expected
    stats = _stats(results, models, wall, n, reference.sample_period_s, solver, err_none,
                   err_comp, ed_none, ed_comp, u_c, cfg)
    stats["chunks_resolved"] = resolved
    return Compensation(reference=reference, u_c_V=u_c, error_none_um=err_none,
                        error_comp_um=err_comp, stats=stats)


def _stats(results, models, wall, n, Ts, solver, err_none, err_comp, ed_none, ed_comp, u_c,
           cfg) -> dict:
    axes = {}
    for j, m in enumerate(models):
        rs = [r for r in results if r.axis == j]
        it = np.concatenate([r.iterations for r in rs])
        lat = np.concatenate([r.latency_s for r in rs])
        cpu = np.concatenate([r.cpu_s for r in rs])
        du = np.abs(np.diff(u_c[:, j]))
        axes[m.name] = {
            "chunks": len(rs),
            "windows": int(it.size),
            "subproblems": int(it.sum()),
            "iterations_mean": float(it.mean()),
            "iterations_max": int(it.max()),
            "failed_windows": int(sum(int(r.failed.sum()) for r in rs)),
            "ramp_samples": int(sum(r.ramp_samples for r in rs)),
            "solve_time_s": float(lat.sum()),
            "latency_p50_ms": float(np.percentile(lat, 50) * 1e3),
            "latency_p99_ms": float(np.percentile(lat, 99) * 1e3),
            "cpu_time_s": float(cpu.sum()),
            "cpu_latency_p50_ms": float(np.percentile(cpu, 50) * 1e3),
            "cpu_latency_p99_ms": float(np.percentile(cpu, 99) * 1e3),
            "window_cost_um2": float(sum(float(r.cost_um2.sum()) for r in rs)),
            "max_abs_du_V": float(du.max()) if du.size else 0.0,
            "error_none_max_um": float(np.abs(err_none[:, j]).max()),
            "error_comp_max_um": float(np.abs(err_comp[:, j]).max()),
            "error_none_rms_um": float(np.sqrt(np.mean(err_none[:, j] ** 2))),
            "error_comp_rms_um": float(np.sqrt(np.mean(err_comp[:, j] ** 2))),
            "friction_error_none_max_um": float(ed_none[j]),
            "friction_error_comp_max_um": float(ed_comp[j]),
        }
    return {"method": "nmpfp-nlp" if solver == NLP_SOLVER else "nmpfp", "solver": solver,
            "n_p": cfg.n_p, "n_c": cfg.n_c, "n_apply": cfg.n_apply, "du_max_V": cfg.du_max_V,
            "wall_time_s": float(wall), "motion_s": float(n * Ts),
            "real_time_factor": float(n * Ts / wall) if wall > 0 else float("inf"),
            "axes": axes}

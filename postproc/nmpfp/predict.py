"""Prediction of the friction-induced tracking error over one window, eqs. (10), (12)-(16).

At window start k the optimiser knows the state of the actual (friction) system
x(k) = [P(k), ω(k), q(k-1), R(k-1)], the compensation u_c(k) already committed, and
the positions P*(k+1 … k+n_p) of the ideal friction-free system (9), which do not
depend on u_c and are simulated once per trajectory. For a sequence of increments
Δu_c(k … k+n_c-1) (u_c held after k+n_c, eq. 13) it predicts

    E = 1e3 · (P(k+1 … k+n_p) − P*(k+1 … k+n_p))        µm, eq. (16)

and, on request, the exact sensitivity G = ∂E/∂z of the nonlinear model along the
iterate, by tangent-linear propagation through the branches of eq. (7).

Scaling (so the solver sees numbers of order one): the decision is z = Δu_c / Δū,
z ∈ [−1, 1]^n_c (eq. 17), and errors are in µm; G is in µm per unit z.

**Friction-scale robust cost** (``nmpfp.friction_scales`` of the machine file). With
scales s_1 … s_m the predictor holds m friction models, eq. (7) with every level × s_i
(the paper's Section 4.2 robustness study, made part of the cost), each with its own
state x_i (they stick and slip at different times under the same u_c), and stacks

    E = [E_1; …; E_m] / √m,      J = ‖E‖² = (1/m) Σ_i ‖E_i(z)‖²

so J is the mean of eq. (14) over the models. One scale (1.0) is the paper's cost.

**Input weight** (``nmpfp.input_weight`` μ, µm² per V², 0 = the paper's cost). Where the
drive sticks in the model, u_c inside the static band changes nothing (eq. 7 balances
it), so the optimiser may hold a break-away level long before the motion; on a real
drive that load moves the table by pre-sliding and winds the integrator up. With μ > 0
the rows √μ·u_c(k … k+n_p-1) (V) follow E, J = ‖E‖² + μ‖U‖², the usual MPC input
weight: the same pre-push, just in time.

Measured on the strict plant (``machines/plants/lugre_strict.yaml``: LuGre pre-sliding,
friction × 1.1 / 0.9 / 0.9 on X / Y / Z, J, B ± 10 %), max tracking error X / Y / Z µm
(the paper's cost: circle 11.4 / 9.6 / 12.6, fan 11.1 / 10.5 / 0):

==========================  ======================  ===================  ================
cost                        circle3d_ref            fan                  nominal circle
==========================  ======================  ===================  ================
scales [0.9, 1.0, 1.1]      9.2 / 7.6 / 11.9        13.5 / 8.4           4.0 / 6.3 / 5.3
input_weight 0.1            8.2 / 9.6 / 12.7        11.0 / 10.2          3.2 / 5.4 / 5.3
==========================  ======================  ===================  ================

Neither is better everywhere (the mean over scales hedges: it helps the axes whose plant
friction is lower than believed and costs the one where it is higher), so both stay off
by default. A worst-model (min-max) cost, an SOCP, was no better (circle 9.6 / 8.6 / 10.9,
fan 13.8 / 9.1) at a third of the speed and was not kept. Three models cost the sparse
Clarabel subproblem 4× (circle real-time factor 1.19 -> 0.29 on one core); the dense
``piqp`` back end stays above 1 (3.33 -> 1.44), so use it with the robust cost.

**Rest weight** (``nmpfp.rest_weight`` μ_rest, µm² per V², default 1). The input-weight rows,
weighted only where the axis' reference stands still, R(k+i) = R(k+i-1): there the model
cannot tell a held u_c from none, and the paper's cost leaves u_c wandering inside the static
band (0.6-1.0 V through a 250 ms hold); a real drive creeps under that load and its
integrator winds against it, so the next break-away comes at the wrong time. With μ_rest the
optimiser returns u_c to zero on a still axis and pre-pushes a start just in time; during
motion the cost is eq. (14). On the nominal model the predicted maxima do not change
(circle, fan, pocket: equal to 0.01 µm). On the strict plant, max X / Y / Z µm, paper's
cost -> rest weight: circle3d_ref 11.4 / 9.6 / 12.6 -> 8.2 / 9.6 / 12.6 (rms 1.74 / 1.80 /
2.03 -> 1.13 / 1.06 / 1.58), fan 11.8 / 10.5 -> 11.8 / 10.5 (rms 2.41 / 2.27 -> 2.14 / 1.73),
pocket 46.4 / 50.2 / 43.0 -> 29.6 / 40.2 / 18.4 (still poor: after a long rest the model's
integrator state, set by a rigid stick, is not the creeping drive's, and the break-away
u_c is planned from it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from postproc.config import NmpfpConfig
from postproc.drive.model import AxisModel
from postproc.drive.step import at_rest_state
from postproc.nmpfp import kernels


def cost_models(model: AxisModel, cfg: NmpfpConfig, rest: bool = False
                ) -> tuple[list[AxisModel], int]:
    """The axis model behind every friction row of the cost, and the nominal row.

    Rows are ``cfg.friction_scales`` (eq. 7's levels × s) times the pre-sliding travels of
    ``cfg.presliding_scenarios_um`` (:func:`postproc.drive.friction.creep`; empty: the
    machine file's own ``friction.presliding_um``), scale after scale. The nominal row is
    the scale nearest 1 with the travel nearest the machine file's. With
    ``cfg.presliding_in == "rest"`` the windows' rows are rigid, and the travels serve only
    the states where chunks start after a rest (``rest=True``: those rows).
    """
    static = cfg.friction_scales_levels == "static"
    travels = cfg.presliding_scenarios_um or (model.friction.presliding_um,)
    if cfg.presliding_in == "rest" and not rest:
        out = [replace(model, friction=replace(model.friction.scaled(f, static),
                                               presliding_um=0.0))
               for f in cfg.friction_scales for _ in travels]
        return out, cost_models(model, cfg, True)[1]
    out = [replace(model, friction=replace(model.friction.scaled(f, static), presliding_um=t))
           if t != model.friction.presliding_um else
           replace(model, friction=model.friction.scaled(f, static))
           for f in cfg.friction_scales for t in travels]
    scales = np.asarray(cfg.friction_scales, dtype=float)
    i_s = int(np.argmin(np.abs(scales - 1.0)))
    i_t = int(np.argmin(np.abs(np.asarray(travels) - model.friction.presliding_um)))
    return out, i_s * len(travels) + i_t


@dataclass(frozen=True)
class Predictor:
    """The window predictor of one axis.

    Attributes
    ----------
    M : (6, 4) ndarray
        Packed closed-loop model (:func:`postproc.drive.step.pack_matrices`).
    fp : (11,) ndarray
        Friction parameters of eq. (7).
    n_p, n_c : int
        Prediction and control horizons.
    du_max_V : float
        Δū of eq. (17), the scale of z.
    fps : (m, 11) ndarray
        The friction models of the cost (row ``nominal`` is ``fp``); one row by default.
    nominal : int
        The row of ``fps`` that is the machine file's friction (scale 1.0, or the one
        nearest to it).
    input_weight : float
        μ, µm² per V² (0: none).
    rest_weight : float
        μ_rest, µm² per V², added to μ at the samples where the reference stands still.
    """

    M: np.ndarray
    fp: np.ndarray
    n_p: int
    n_c: int
    du_max_V: float
    fps: np.ndarray | None = None
    nominal: int = 0
    input_weight: float = 0.0
    rest_weight: float = 0.0

    def __post_init__(self):
        if self.fps is None:
            object.__setattr__(self, "fps", self.fp[None, :].copy())
        # asked for at every prediction: computed once (replace() builds a new instance)
        object.__setattr__(self, "_width", 5 if np.any(self.fps[:, 10] > 0.0) else 4)

    @classmethod
    def from_model(cls, model: AxisModel, cfg: NmpfpConfig) -> "Predictor":
        """Build from an axis model and the optimiser settings (the rows of :func:`cost_models`)."""
        models, nominal = cost_models(model, cfg)
        fps = np.array([m.friction_tuple for m in models], dtype=float)
        return cls(M=model.packed,
                   fp=fps[nominal].copy(), n_p=cfg.n_p, n_c=cfg.n_c, du_max_V=cfg.du_max_V,
                   fps=fps, nominal=nominal, input_weight=cfg.input_weight,
                   rest_weight=cfg.rest_weight)

    def with_start_scenarios(self, k: int, nominal_scenario: int = 0) -> "Predictor":
        """This predictor with every friction model repeated for ``k`` start states.

        Row ``i·m + j`` of the new ``fps`` is start scenario i with friction model j (m the
        models of ``fps``), so a (k·m, 4) state stacks the scenarios' (m, 4) states; the
        nominal row is scenario ``nominal_scenario`` with the nominal friction.
        """
        if k == 1:
            return self
        m = self.n_models
        return replace(self, fps=np.tile(self.fps, (k, 1)),
                       nominal=nominal_scenario * m + self.nominal)

    @property
    def n_models(self) -> int:
        """m, the number of friction models in the cost."""
        return self.fps.shape[0]

    @property
    def weighted(self) -> bool:
        """Whether E carries the input-weight block (μ or μ_rest > 0)."""
        return self.input_weight > 0 or self.rest_weight > 0

    @property
    def n_blocks(self) -> int:
        """Blocks of n_p rows in E: one per friction model, one more for the input weight."""
        return self.n_models + (1 if self.weighted else 0)

    def input_weights(self, x0: np.ndarray, R_mm: np.ndarray) -> np.ndarray:
        """√μ_i of the rows √μ_i·u_c(k+i), i = 0 … n_p-1, (n_p,) √(µm²/V²).

        μ_i = μ + μ_rest where the reference stands still, R(k+i) = R(k+i-1)
        (R(k-1) from the state ``x0``), else μ.
        """
        still = np.empty(self.n_p, dtype=bool)
        still[0] = R_mm[0] == self.nominal_state(x0)[3]
        still[1:] = R_mm[1:self.n_p] == R_mm[:self.n_p - 1]
        return np.sqrt(self.input_weight + self.rest_weight * still)

    @property
    def n_rows(self) -> int:
        """Length of E: n_blocks · n_p."""
        return self.n_blocks * self.n_p

    @property
    def state_width(self) -> int:
        """Entries of a model's state: 5 when a row has pre-sliding (the bristle z), else 4."""
        return self._width

    def states(self, x0: np.ndarray) -> np.ndarray:
        """x0 as (m, :attr:`state_width`): a (4,) state is the same for every model (e.g. at
        rest); a 4-wide state of a pre-sliding row gets the bristle that holds it at rest
        (:func:`postproc.drive.step.at_rest_state`)."""
        x0 = np.asarray(x0, dtype=float)
        x = np.tile(x0, (self.n_models, 1)) if x0.ndim == 1 else x0
        if x.shape[1] >= self.state_width:
            return x[:, :self.state_width]   # a rest state's bristle, for rigid rows
        out = np.zeros((x.shape[0], self.state_width))
        for i in range(x.shape[0]):
            out[i, :x.shape[1]] = x[i]
            if self.fps[i, 10] > 0.0:
                out[i] = at_rest_state(self.M, self.fps[i], x[i])
        return out

    def nominal_state(self, x0: np.ndarray) -> np.ndarray:
        """The nominal model's state (:attr:`state_width`) out of a (4,) or (m, 4) ``x0``."""
        x0 = np.asarray(x0, dtype=float)
        x = x0 if x0.ndim == 1 else x0[self.nominal]
        return x[:self.state_width] if x.shape[0] >= self.state_width else \
            self.states(x)[self.nominal]

    def advance(self, x: np.ndarray, uc0_V: float, R_mm: np.ndarray, du_V: np.ndarray,
                x_out: np.ndarray) -> None:
        """Apply increments ``du_V`` to every model: (m, 4) state ``x`` -> ``x_out``."""
        P = np.empty(R_mm.shape[0])
        x_out[:] = x           # a rigid row of a pre-sliding cost keeps its (unused) z
        for i in range(self.n_models):
            kernels.rollout(self.M, self.fps[i], R_mm, float(uc0_V), du_V, x[i], P, None,
                            x_out[i])

    def window(self, x0: np.ndarray, uc0_V: float, R_mm: np.ndarray,
               Pstar_mm: np.ndarray) -> "Window":
        """The prediction of one window start: what :meth:`errors` needs besides z, prepared
        once (the SCP evaluates E at a dozen iterates per window)."""
        return Window(self, x0, uc0_V, R_mm, Pstar_mm)

    def errors(self, x0: np.ndarray, uc0_V: float, R_mm: np.ndarray, Pstar_mm: np.ndarray,
               z: np.ndarray, G_out: np.ndarray | None = None,
               dd_out: np.ndarray | None = None) -> np.ndarray:
        """Friction-induced errors E(z) over the window, and optionally G = ∂E/∂z.

        Parameters
        ----------
        x0 : (4,) or (m, 4) ndarray
            [P(k), ω(k), q(k-1), R(k-1)] of the actual system (per friction model).
        uc0_V : float
            u_c(k).
        R_mm : (n_p,) ndarray
            R(k … k+n_p-1).
        Pstar_mm : (n_p,) ndarray
            P*(k+1 … k+n_p) of the ideal system (9).
        z : (n_c,) ndarray
            Δu_c(k … k+n_c-1) / Δū.
        G_out : (n_rows, n_c) ndarray, optional, written
            ∂E/∂z in µm per unit z (each block lower triangular: row i, column j ≠ 0
            only for j < i).
        dd_out : (n_rows, 2) ndarray, optional, written with G_out
            ∂d/∂ω, ∂d/∂u_a of eq. (7) along the window, model after model (zeros in
            the input-weight block).

        Returns
        -------
        E : (n_rows,) ndarray
            e_d(k+1 … k+n_p) in µm, eq. (10), model after model, each × 1/√m; then,
            with an input weight, √μ_i·u_c(k+i), i = 0 … n_p-1 (:meth:`input_weights`).
        """
        return self.window(x0, uc0_V, R_mm, Pstar_mm).errors(z, G_out, dd_out)


class Window:
    """:meth:`Predictor.errors` at one window start, x0, u_c(k), R and P* fixed
    (:meth:`Predictor.window`): E(z) and G(z) for any iterate z."""

    __slots__ = ("pred", "uc0_V", "R_mm", "Pstar_mm", "x_nominal", "xs", "weights")

    def __init__(self, pred: Predictor, x0: np.ndarray, uc0_V: float, R_mm: np.ndarray,
                 Pstar_mm: np.ndarray):
        self.pred = pred
        self.uc0_V = float(uc0_V)
        self.R_mm = R_mm
        self.Pstar_mm = Pstar_mm
        self.x_nominal = pred.nominal_state(x0)
        self.xs = pred.states(x0) if pred.n_models > 1 else None
        self.weights = pred.input_weights(x0, R_mm) if pred.weighted else None

    def errors(self, z: np.ndarray, G_out: np.ndarray | None = None,
               dd_out: np.ndarray | None = None) -> np.ndarray:
        """E(z), (n_rows,) µm, and optionally G = ∂E/∂z and eq. (7)'s derivatives
        (:meth:`Predictor.errors`)."""
        pred = self.pred
        m, n_p = pred.n_models, pred.n_p
        if m == 1:
            # one friction model (the default cost): the whole of E and G in one compiled loop
            E = np.empty(pred.n_rows)
            if G_out is not None and dd_out is None:
                dd_out = np.empty((pred.n_rows, 2))
            kernels.window_errors(pred.M, pred.fp, self.R_mm, self.uc0_V, z, pred.du_max_V,
                                  self.x_nominal, self.Pstar_mm, self.weights, E, G_out, dd_out)
            return E
        if self.weights is None:
            return self._model_errors(z, G_out, dd_out)
        E = np.empty(pred.n_rows)
        E[:m * n_p] = self._model_errors(z, None if G_out is None else G_out[:m * n_p],
                                         None if dd_out is None else dd_out[:m * n_p])
        if G_out is not None and dd_out is None:
            dd_out = np.empty((pred.n_rows, 2))
        kernels.weight_rows(self.uc0_V, z, pred.du_max_V, self.weights, m * n_p, E, G_out,
                            dd_out)
        return E

    def _model_errors(self, z, G_out, dd_out) -> np.ndarray:
        """The friction rows of E (and G) of a cost of several models (one: the kernel)."""
        pred = self.pred
        m, n_p = pred.n_models, pred.n_p
        du = z * pred.du_max_V
        xs = self.xs
        w = 1.0 / np.sqrt(m)
        E = np.empty(m * n_p)
        for i in range(m):
            rows = slice(i * n_p, (i + 1) * n_p)
            kernels.rollout(pred.M, pred.fps[i], self.R_mm, self.uc0_V, du, xs[i], E[rows],
                            None if G_out is None else G_out[rows],
                            None, None if dd_out is None else dd_out[rows])
            E[rows] = (E[rows] - self.Pstar_mm) * (1e3 * w)
        if G_out is not None:
            G_out *= 1e3 * pred.du_max_V * w
        return E


def jacobian_sparsity(n_p: int, n_c: int, n_models: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Structural non-zeros of G: (row i, column j) with j < i (causality, eq. 15), per model."""
    rows, cols = np.tril_indices(n_p, -1, n_c)
    if n_models == 1:
        return rows, cols
    return (np.concatenate([rows + i * n_p for i in range(n_models)]),
            np.tile(cols, n_models))

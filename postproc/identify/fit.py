"""Fitting the Stribeck friction of eq. (7), J and B of eq. (1) to an identification log.

Per axis (the servo constants r_g, K_a, K_t come from the machine file, as in the paper):

*Steady points.* Every cruise of the commanded position (constant commanded speed,
``min_cruise_s`` or longer) gives one point: its part after ``settle_s`` (at most its
second half) is taken as settled if the control signal has no trend (the two halves of
the window agree), the measured speed no stick-slip, and the mean no limit cycle. The
point is (ω, ū): the screw speed from a straight-line fit of the measured position, and
the mean control signal. At a settled speed eq. (1) gives

    ū = d(ω) + b·ω,      b = B / (K_a K_t)                          (V)

*Stribeck fit.* Both directions at once, weighted least squares on the points, with
the sliding branches of eq. (7) in magnitudes and one viscous slope b:

    |ū| = d_s e^{-|ω|/|Ω₁|} + d_c (1 - e^{-|ω|/|Ω₂|}) + b |ω|

parametrised so that d_s ≥ d_c ≥ 0, b ≥ 0 and d_s/Ω₁ ≥ d_c/Ω₂ (the curve falls from d_s
as ω leaves zero, the Stribeck effect; a free Ω₂ could otherwise bend it into a hump and
leave its ω → 0 limit to chance). Per direction the tied form Ω₁ = Ω₂
(Table 1's X axis) is kept unless the free one lowers the Bayesian information
criterion. **d_s is the limit of the fitted sliding branch at ω → 0⁺**, which is what
eq. (7) means (its sliding branch equals d_s at ω = 0); the break-away level seen at
the start of each pass is reported beside it as a check only. Uncertainties are the
least-squares covariance scaled by the residual variance.

*Inertia.* In the acceleration phases (|commanded acceleration| above
``accel_fraction`` of the limit, sliding well above the Stribeck region) the rigid-body
equation (1)

    J ω̇ = K_a K_t (u - d(ω)) - B ω

is solved for J by least squares, with B from the steady fit and d from the fitted
curve. ω and ω̇ come from the measured position through one zero-phase low-pass filter,
which is applied to u as well, so filter lag cancels and encoder quantization is
averaged out. Its uncertainty is the standard error of J over the separate
acceleration ramps. A joint (J, B) solve of the same equation is reported as a check of
the steady-state B.

*Pre-sliding* (:func:`fit_presliding`, the plan's reversal test). Held at rest between
+a and −a, a sticking drive's table sits where its pre-sliding spring holds the control
signal, so each reversal (dwells at +a, −a, +a, −a) gives the stiffness k = ΔU/ΔP from the
means of the control signal and of the measured position over the second half of each
dwell, combined as (x₀ − 3x₁ + 3x₂ − x₃)/4, which cancels a linear drift (creep under the
encoder's dither). The travel at the static level, ``friction.presliding_um`` of the
machine file (:func:`postproc.drive.friction.creep`), is d̄_s/k, d̄_s the mean of the
fitted d_s⁺ and |d_s⁻|: the median over the reversals whose swing ΔU stays below d̄_s (in
pre-sliding) and whose ΔP is at least ``presliding_min_um`` (resolved). A drive whose
table does not follow (ΔP below that at every swing below d̄_s, or of the wrong sign) is
rigid at this resolution: 0.

Units: mm, s, rad, V, N·m, kg·m².
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.optimize
import scipy.signal

from postproc.identify.log import IdentLog, LogFileError
from postproc.config import AXIS_NAMES, Machine, StribeckParams
from postproc.config.machine import presliding_max_um
from postproc.drive.friction import sliding_branch, sliding_friction


@dataclass(frozen=True)
class FitSettings:
    """Thresholds of the log analysis.

    Attributes
    ----------
    min_duration_s : float
        Shorter logs are refused.
    min_cruise_s : float
        Shortest constant-speed stretch of the commanded position used as a steady point.
    settle_s : float
        Start of the steady window after the start of a cruise (at most half the cruise).
    cruise_accel_fraction : float
        |commanded acceleration| below this fraction of the axis limit counts as cruise.
    settle_tol_V : float
        Largest trend (first vs second half of the window) of a settled control signal,
        beside 4 of its standard errors.
    speed_cv_max : float
        Largest relative spread of the measured speed over a settled window (stick-slip).
    n_blocks : int
        Blocks per window for the standard error of the mean control signal.
    min_points : int
        Settled speeds needed per direction.
    min_slow_points, slow_factor : int, float
        Settled speeds needed per direction below ``slow_factor`` × Ω_ω, where the
        Stribeck curve bends.
    filter_hz : float
        Cut-off of the zero-phase filter of the inertia fit.
    accel_fraction : float
        |commanded acceleration| above this fraction of the limit is used for J.
    sigma_floor_V : float
        Added in quadrature to each point's standard error (DAC and model limits).
    sigma_outlier : float
        A window whose mean control signal is this many times less certain than the
        median window is rejected (limit cycle).
    spread_outlier : float
        A window whose control signal has this many times the median rms about its mean
        is rejected (limit cycle).
    presliding_min_dwell_s : float
        Shortest still stretch of the commanded position used by the reversal test.
    presliding_max_um : float
        Largest reversal amplitude read as a pre-sliding test (µm).
    presliding_min_um : float
        Smallest position swing ΔP that resolves a stiffness (µm; the encoder's counts).
    """

    min_duration_s: float = 2.0
    min_cruise_s: float = 0.4
    settle_s: float = 0.6
    cruise_accel_fraction: float = 0.02
    settle_tol_V: float = 2e-3
    speed_cv_max: float = 0.05
    n_blocks: int = 8
    min_points: int = 5
    min_slow_points: int = 3
    slow_factor: float = 10.0
    filter_hz: float = 20.0
    accel_fraction: float = 0.3
    sigma_floor_V: float = 2e-4
    sigma_outlier: float = 8.0
    spread_outlier: float = 3.0
    presliding_min_dwell_s: float = 0.8
    presliding_max_um: float = 10.0
    presliding_min_um: float = 0.15


@dataclass(frozen=True)
class SteadyPoints:
    """The cruise windows of one axis (M windows), arrays (M,).

    ``settled`` marks the points the fit uses; ``why`` says why the others were not.
    """

    omega_rad_s: np.ndarray
    u_V: np.ndarray
    sigma_u_V: np.ndarray
    t_start_s: np.ndarray
    t_end_s: np.ndarray
    settled: np.ndarray
    why: tuple[str, ...]


@dataclass(frozen=True)
class AxisIdentification:
    """The identified parameters of one axis, with 1-sigma uncertainties.

    ``sigma`` maps the names of :class:`StribeckParams` fields and ``J_kg_m2``,
    ``B_kg_m2_per_s`` to standard deviations (same units).
    """

    name: str
    friction: StribeckParams
    J_kg_m2: float
    B_kg_m2_per_s: float
    sigma: dict[str, float]
    tied: tuple[bool, bool]                # Ω₁ = Ω₂ kept in the +, - direction
    steady: SteadyPoints
    steady_residual_rms_V: float
    steady_residual_max_V: float
    J_residual_rms_Nm: float
    n_ramps: int
    B_accel_kg_m2_per_s: float             # joint (J, B) solve, a check
    breakaway_V: tuple[float, float]       # median break-away u (+, -), a check; NaN if none
    notes: tuple[str, ...] = field(default_factory=tuple)
    # the reversal test (fit_presliding): (amplitude µm, ΔP µm, ΔU V) per reversal found;
    # the travel is friction.presliding_um (0: rigid, or no reversal test in the log)
    reversals: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class Identification:
    """The result for every identified axis."""

    machine: str
    log: str
    axes: tuple[AxisIdentification, ...]

    def axis(self, name: str) -> AxisIdentification:
        for a in self.axes:
            if a.name == name:
                return a
        raise KeyError(name)


# --------------------------------------------------------------------------- helpers
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the True runs of a boolean array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    pad = n // 2
    xp = np.pad(x, (pad, n - 1 - pad), mode="edge")
    c = np.cumsum(np.concatenate([[0.0], xp]))
    return (c[n:] - c[:-n]) / n


def commanded_motion(cmd_mm: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Commanded speed (mm/s) and acceleration (mm/s²) of one axis, (N,) each.

    Lightly smoothed (11 samples) so printed positions with few decimals still work.
    """
    v = _moving_average(np.gradient(cmd_mm, dt_s), 11)
    a = _moving_average(np.gradient(v, dt_s), 11)
    return v, a


# --------------------------------------------------------------------------- checks
def check_axis_log(log: IdentLog, j: int, settings: FitSettings) -> None:
    """Refuse an axis' log that cannot be identified (short, unmoved, clipped).

    Raises
    ------
    LogFileError
        Saying what the log lacks.
    """
    name = AXIS_NAMES[j]
    src = log.source or "<log>"
    dur = log.t_s[-1] - log.t_s[0]
    if dur < settings.min_duration_s:
        raise LogFileError(f"{src}: the log is too short: {dur:.3g} s; the identification needs "
                           f"at least {settings.min_duration_s:g} s (run the whole program of "
                           f"'postproc identify --plan')")
    cmd, meas, u = log.cmd_mm[:, j], log.meas_mm[:, j], log.u_V[:, j]
    span_cmd = float(np.ptp(cmd))
    span_meas = float(np.ptp(meas))
    if span_cmd < 1e-3:
        raise LogFileError(f"{src}: axis {name} never moved: {name.lower()}_cmd_mm stays at "
                           f"{cmd[0]:g} mm (did the identification program run on this axis?)")
    if span_meas < 0.05 * span_cmd:
        raise LogFileError(f"{src}: axis {name} never moved: {name.lower()}_meas_mm spans only "
                           f"{span_meas * 1e3:.3g} µm while the command spans {span_cmd:g} mm "
                           f"(drive disabled, or the wrong feedback column?)")
    for extreme in (float(np.max(u)), float(np.min(u))):
        at = u == extreme
        longest = max((b - a for a, b in _runs(at)), default=0)
        if extreme != 0.0 and longest * log.sample_period_s >= 0.02:
            k = int(np.flatnonzero(at)[0])
            raise LogFileError(f"{src}: axis {name}: the control signal {name.lower()}_u_V is "
                               f"clipped at {extreme:g} V ({longest} samples in a row from "
                               f"t = {log.t_s[k]:g} s): the drive saturates, so the friction "
                               f"cannot be read from it; lower the speeds or accelerations")


# --------------------------------------------------------------------------- steady points
def steady_points(log: IdentLog, j: int, rg_mm_per_rad: float, accel_limit_mm_s2: float,
                  omega_zero_rad_s: float, settings: FitSettings) -> SteadyPoints:
    """The settled (ω, ū) points of one axis' cruises.

    Parameters
    ----------
    log : IdentLog
    j : int
        Axis index.
    rg_mm_per_rad : float
    accel_limit_mm_s2 : float
        Scale of the cruise test on the commanded acceleration.
    omega_zero_rad_s : float
        Ω_ω; slower cruises are not steady sliding.
    settings : FitSettings

    Returns
    -------
    SteadyPoints
    """
    dt = log.sample_period_s
    cmd, meas, u = log.cmd_mm[:, j], log.meas_mm[:, j], log.u_V[:, j]
    v, a = commanded_motion(cmd, dt)
    cruise = ((np.abs(a) <= settings.cruise_accel_fraction * accel_limit_mm_s2)
              & (np.abs(v) > 0.5 * omega_zero_rad_s * rg_mm_per_rad))
    rows = []
    for s, e in _runs(cruise):
        if (e - s) * dt < settings.min_cruise_s:
            continue
        # the run's ends still carry the smoothing of `a`: trim 10 samples each side
        s, e = s + 10, e - 10
        # skip the integrator's settling; keep at least the second half
        w0 = min(s + int(round(settings.settle_s / dt)), s + (e - s) // 2)
        idx = np.arange(w0, e)
        t = log.t_s[idx] - log.t_s[w0]
        slope = np.polyfit(t, meas[idx], 1)[0]
        omega = slope / rg_mm_per_rad
        nb = settings.n_blocks
        blocks = np.array_split(idx, nb)
        bu = np.array([u[b].mean() for b in blocks])
        # block speeds from straight-line fits: robust to encoder quantization
        bv = np.array([np.polyfit(log.t_s[b], meas[b], 1)[0] for b in blocks])
        ubar = float(u[idx].mean())
        sig = float(bu.std(ddof=1) / math.sqrt(nb))
        # settled: no trend between the two halves of the window
        q = len(idx) // 2
        trend = abs(u[idx[:q]].mean() - u[idx[q:]].mean())
        why = ""
        if abs(v[s:e].mean()) * 1.5 < abs(slope) or abs(slope) < 0.5 * abs(v[s:e].mean()):
            why = (f"measured speed {slope:.4g} mm/s far from the commanded "
                   f"{v[s:e].mean():.4g} mm/s")
        elif np.std(bv) > settings.speed_cv_max * abs(bv.mean()):
            why = f"stick-slip: measured speed varies by {np.std(bv) / abs(bv.mean()):.0%}"
        elif trend > max(settings.settle_tol_V, 4 * sig * math.sqrt(2.0)):
            why = f"not settled: control signal drifts by {trend * 1e3:.2g} mV"
        elif abs(omega) <= omega_zero_rad_s:
            why = f"|ω| = {abs(omega):.3g} rad/s inside the zero band Ω_ω"
        rows.append((omega, ubar, sig, log.t_s[s], log.t_s[e - 1], not why, why,
                     float(u[idx].std())))
    if not rows:
        return SteadyPoints(*(np.empty(0) for _ in range(5)), np.empty(0, dtype=bool), ())
    # A limit cycle (the drive dipping into stiction at the lowest speeds) leaves the mean
    # speed right but not the mean control signal; it shows as a control signal that
    # swings far more than in the other windows (where only noise moves it), or as a mean
    # far less certain than theirs.
    ok = np.array([bool(r[5]) for r in rows])
    sig_all = np.array([r[2] for r in rows])
    spread = np.array([r[7] for r in rows])
    ref = ok if ok.any() else np.ones(len(rows), dtype=bool)
    typ_sig, typ_spread = float(np.median(sig_all[ref])), float(np.median(spread[ref]))
    for i, r in enumerate(rows):
        if not r[5]:
            continue
        if r[7] > settings.spread_outlier * typ_spread and r[7] > settings.sigma_floor_V:
            rows[i] = r[:5] + (False, f"limit cycle: control signal swings by "
                                      f"{r[7] * 1e3:.2g} mV rms, {r[7] / typ_spread:.0f}x the "
                                      f"typical window", r[7])
        elif r[2] > settings.sigma_outlier * typ_sig and r[2] > settings.sigma_floor_V:
            rows[i] = r[:5] + (False, f"unsteady: mean control signal uncertain to "
                                      f"{r[2] * 1e3:.2g} mV, {r[2] / typ_sig:.0f}x the typical "
                                      f"window (limit cycle)", r[7])
    cols = list(zip(*rows))
    return SteadyPoints(omega_rad_s=np.array(cols[0]), u_V=np.array(cols[1]),
                        sigma_u_V=np.array(cols[2]), t_start_s=np.array(cols[3]),
                        t_end_s=np.array(cols[4]), settled=np.array(cols[5], dtype=bool),
                        why=tuple(cols[6]))


# --------------------------------------------------------------------------- Stribeck fit
def _branch_jac(w, ds, dc, o1, o2):
    """∂/∂(d_s, d_c, Ω₁, Ω₂) of the magnitude branch, (n, 4)."""
    e1, e2 = np.exp(-w / o1), np.exp(-w / o2)
    return np.column_stack([e1, 1.0 - e2, ds * e1 * w / o1**2, -dc * e2 * w / o2**2])


@dataclass(frozen=True)
class _StribeckFit:
    params: tuple[tuple[float, float, float, float], tuple[float, float, float, float]]
    b: float
    cov_pos: np.ndarray        # (5, 5) over (ds, dc, Ω1, Ω2, b)
    cov_neg: np.ndarray
    tied: tuple[bool, bool]
    residual_V: np.ndarray


def fit_stribeck(omega_rad_s: np.ndarray, u_V: np.ndarray, sigma_u_V: np.ndarray,
                 sigma_floor_V: float = 2e-4) -> _StribeckFit:
    """Weighted least squares of eq. (7)'s sliding branches plus a viscous slope.

    Parameters
    ----------
    omega_rad_s, u_V, sigma_u_V : (M,) arrays
        Settled points of both directions.
    sigma_floor_V : float

    Returns
    -------
    _StribeckFit
        Magnitudes per direction (d_s, d_c, Ω₁, Ω₂), the slope b (V per rad/s), the
        covariances, which directions kept Ω₁ = Ω₂, and the residuals (V).
    """
    w = np.abs(omega_rad_s)
    y = np.abs(u_V)
    wt = 1.0 / np.sqrt(sigma_u_V**2 + sigma_floor_V**2)
    side = [omega_rad_s > 0, omega_rad_s < 0]
    # starting values: Coulomb level and viscous slope from the fast third of each side
    b0s, dc0, ds0 = [], [], []
    for m in side:
        ws, ys = w[m], y[m]
        order = np.argsort(ws)
        fast = order[len(order) * 2 // 3:]
        slope, icpt = np.polyfit(ws[fast], ys[fast], 1) if len(fast) >= 2 else (0.0, ys.mean())
        b0s.append(max(slope, 0.0))
        dc0.append(max(icpt, 1e-3))
        ds0.append(ys[order[0]])
    b0 = float(np.mean(b0s))
    w_lo, w_hi = float(w.min()), float(w.max())

    # Free form: Ω₂ = Ω₁ (d_c/d_s) e^σ with σ ≥ 0, i.e. d_s/Ω₁ ≥ d_c/Ω₂: the curve falls
    # from d_s at ω = 0⁺ (the Stribeck effect) instead of rising to a hump, which would
    # make the ω → 0 limit, d_s, arbitrary.
    def unpack(x, tied):
        out, i = [], 0
        for t in tied:
            dc, delta, l1 = x[i], x[i + 1], x[i + 2]
            ds = dc + delta
            o1 = math.exp(l1)
            o2 = o1 if t else o1 * (dc / ds if ds > 0 else 1.0) * math.exp(x[i + 3])
            i += 3 if t else 4
            out.append((ds, dc, o1, max(o2, 1e-12)))
        return out, x[i]

    def resid(x, tied):
        (pp, pn), b = unpack(x, tied)
        model = np.where(side[0], sliding_branch(w, *pp), sliding_branch(w, *pn)) + b * w
        return (model - y) * wt

    def resid_jac(x, tied):
        (pp, pn), _ = unpack(x, tied)
        cols = []
        for k, (p, t) in enumerate(zip((pp, pn), tied)):
            jn = _branch_jac(w, *p) * side[k][:, None]          # natural parameters
            # chain rule to (d_c, Δ = d_s - d_c, ln Ω₁[, σ])
            ds, dc, o1, o2 = p
            c = [jn[:, 0] + jn[:, 1], jn[:, 0], jn[:, 2] * o1]
            if t:
                c[2] = c[2] + jn[:, 3] * o2
            else:
                g2 = jn[:, 3] * o2                       # ∂r/∂ln Ω₂
                c[0] = c[0] + g2 * ((1.0 / dc if dc > 0 else 0.0) - 1.0 / ds)
                c[1] = c[1] - g2 / ds
                c[2] = c[2] + g2
                c.append(g2)
            cols += c
        cols.append(w)
        return np.column_stack(cols) * wt[:, None]

    best: dict[tuple[bool, bool], tuple[float, np.ndarray]] = {}
    for tied in ((True, True), (True, False), (False, True), (False, False)):
        # decay rates within what the ladder can resolve; the Stribeck excess within reason
        lo, hi = [], []
        for t in tied:
            lo += [0.0, 0.0, math.log(0.05 * w_lo)] + ([] if t else [0.0])
            hi += [np.inf, 10.0 * float(y.max()), math.log(20.0 * w_hi)] + (
                [] if t else [math.log(400.0 * w_hi / w_lo)])
        lo.append(0.0)
        hi.append(np.inf)
        for f0 in (0.5, 1.5, 4.0):
            for ratio in ((1.0,) if all(tied) else (0.5, 2.0)):
                x0 = []
                for k, t in enumerate(tied):
                    o = f0 * w_lo
                    delta = max(ds0[k] - dc0[k] - b0 * w_lo, 1e-3) * math.exp(w_lo / o)
                    ds_ = dc0[k] + delta
                    x0 += [dc0[k], delta, math.log(o)] + (
                        [] if t else [max(math.log(ratio * ds_ / dc0[k]), 0.0)])
                x0.append(b0)
                x0 = np.clip(np.array(x0), np.array(lo) + 1e-12,
                             np.where(np.isfinite(hi), np.array(hi) - 1e-12, np.inf))
                sol = scipy.optimize.least_squares(resid, x0, jac=resid_jac, args=(tied,),
                                                   bounds=(lo, hi), method="trf",
                                                   x_scale="jac", max_nfev=200)
                cost = float(np.sum(sol.fun**2))
                if tied not in best or cost < best[tied][0]:
                    best[tied] = (cost, sol.x)
    n = len(w)

    def bic(tied):
        k = 1 + sum(3 if t else 4 for t in tied)
        rss = max(best[tied][0], 1e-300)
        return n * math.log(rss / n) + k * math.log(n)

    tied = min(best, key=bic)
    (pp, pn), b = unpack(best[tied][1], tied)
    res = np.where(side[0], sliding_branch(w, *pp), sliding_branch(w, *pn)) + b * w - y
    # covariance in the natural parameters: (ds, dc, Ω1[, Ω2]) per side, then b
    cols, names = [], []
    for k, (p, t) in enumerate(zip((pp, pn), tied)):
        jb = _branch_jac(w, *p) * side[k][:, None]
        if t:
            jb = np.column_stack([jb[:, 0], jb[:, 1], jb[:, 2] + jb[:, 3]])
        cols.append(jb)
        names.append(t)
    jac = np.column_stack(cols + [w[:, None]]) * wt[:, None]
    dof = max(n - jac.shape[1], 1)
    s2 = float(np.sum((res * wt) ** 2)) / dof
    cov = np.linalg.pinv(jac.T @ jac) * s2

    def side_cov(k):
        # expand to (ds, dc, Ω1, Ω2, b) with Ω2 ≡ Ω1 when tied
        start = 0 if k == 0 else (3 if tied[0] else 4)
        nk = 3 if tied[k] else 4
        idx = list(range(start, start + nk))
        if tied[k]:
            idx = idx + [idx[2]]
        idx.append(jac.shape[1] - 1)
        return cov[np.ix_(idx, idx)]

    return _StribeckFit(params=(pp, pn), b=float(b), cov_pos=side_cov(0), cov_neg=side_cov(1),
                        tied=tied, residual_V=res)


# --------------------------------------------------------------------------- inertia
def fit_inertia(log: IdentLog, j: int, *, rg_mm_per_rad: float, KaKt_Nm_per_V: float,
                B_kg_m2_per_s: float, friction: StribeckParams, accel_limit_mm_s2: float,
                omega_slide_rad_s: float, settings: FitSettings
                ) -> tuple[float, float, float, int, float]:
    """J from the acceleration phases by least squares on eq. (1).

    Parameters
    ----------
    log : IdentLog
    j : int
    rg_mm_per_rad, KaKt_Nm_per_V : float
        Lead-screw gain and K_a K_t.
    B_kg_m2_per_s : float
        Viscous damping (from the steady fit).
    friction : StribeckParams
        The fitted curve, for d(ω).
    accel_limit_mm_s2 : float
    omega_slide_rad_s : float
        Samples slower than this are left out (stiction and Stribeck region).
    settings : FitSettings

    Returns
    -------
    J, sigma_J : float
        kg·m².
    residual_rms_Nm : float
    n_ramps : int
    B_joint : float
        B of a joint (J, B) solve, a check.

    Raises
    ------
    LogFileError
        If the log has no usable acceleration phase.
    """
    dt = log.sample_period_s
    meas, u = log.meas_mm[:, j], log.u_V[:, j]
    n = len(meas)
    _, a_cmd = commanded_motion(log.cmd_mm[:, j], dt)
    sos = scipy.signal.butter(4, settings.filter_hz, fs=1.0 / dt, output="sos")
    theta = scipy.signal.sosfiltfilt(sos, meas / rg_mm_per_rad)
    omega = np.gradient(theta, dt)
    alpha = np.gradient(omega, dt)
    # u(k) is held over [t_k, t_k+1): centre it on the sample like the central differences
    u_mid = np.concatenate([[u[0]], 0.5 * (u[1:] + u[:-1])])
    uf = scipy.signal.sosfiltfilt(sos, u_mid)
    torque_Nm = KaKt_Nm_per_V * (uf - sliding_friction(omega, friction))
    edge = int(round(0.2 / dt))
    mask = (np.abs(a_cmd) > settings.accel_fraction * accel_limit_mm_s2) & (
        np.abs(omega) > omega_slide_rad_s)
    mask[:edge] = False
    mask[n - edge:] = False
    runs = [(s, e) for s, e in _runs(mask) if e - s >= 10]
    name = AXIS_NAMES[j]
    if not runs:
        raise LogFileError(f"{log.source or '<log>'}: axis {name}: no acceleration phase faster "
                           f"than {omega_slide_rad_s:.3g} rad/s at more than "
                           f"{settings.accel_fraction:.0%} of the {accel_limit_mm_s2:g} mm/s² "
                           f"limit; the log lacks the acceleration passes of the plan")
    idx = np.concatenate([np.arange(s, e) for s, e in runs])
    y = torque_Nm[idx] - B_kg_m2_per_s * omega[idx]
    x = alpha[idx]
    J = float(x @ y / (x @ x))
    res = y - J * x
    per_ramp = []
    for s, e in runs:
        xs = alpha[s:e]
        ys = torque_Nm[s:e] - B_kg_m2_per_s * omega[s:e]
        if xs @ xs > 0:
            per_ramp.append(float(xs @ ys / (xs @ xs)))
    if len(per_ramp) >= 3:
        sigma = float(np.std(per_ramp, ddof=1) / math.sqrt(len(per_ramp)))
    else:
        sigma = float(np.sqrt(res @ res / max(len(x) - 1, 1) / (x @ x)))
    A = np.column_stack([x, omega[idx]])
    (J2, B2), *_ = np.linalg.lstsq(A, torque_Nm[idx], rcond=None)
    return J, sigma, float(np.sqrt(np.mean(res**2))), len(runs), float(B2)


# --------------------------------------------------------------------------- break-away
def breakaway_levels(log: IdentLog, j: int, omega_zero_rad_s: float, rg_mm_per_rad: float
                     ) -> tuple[float, float]:
    """Median control signal at break-away from rest, per direction (V); NaN if none.

    A start is where the commanded speed leaves zero; the break-away is the extreme
    control signal until the measured position has moved Ω_ω·r_g·20 ms past rest.
    """
    dt = log.sample_period_s
    cmd, meas, u = log.cmd_mm[:, j], log.meas_mm[:, j], log.u_V[:, j]
    v, _ = commanded_motion(cmd, dt)
    moving = np.abs(v) > 1e-6
    thr = omega_zero_rad_s * rg_mm_per_rad * 0.02
    out: list[list[float]] = [[], []]
    for s, e in _runs(moving):
        sgn = np.sign(v[min(s + 20, e - 1)])
        if sgn == 0:
            continue
        moved = np.flatnonzero(sgn * (meas[s:e] - meas[s]) > thr)
        if not moved.size:
            continue
        k = s + int(moved[0])
        seg = u[s:k + 1]
        out[0 if sgn > 0 else 1].append(float(seg.max() if sgn > 0 else seg.min()))
    return tuple(float(np.median(o)) if o else float("nan") for o in out)


# --------------------------------------------------------------------------- pre-sliding
def reversal_swings(log: IdentLog, j: int, settings: FitSettings = FitSettings()
                    ) -> list[tuple[float, float, float]]:
    """The reversals at rest of axis ``j``: (amplitude µm, ΔP µm, ΔU V) each.

    A reversal is four consecutive still stretches of the commanded position (each at
    least ``presliding_min_dwell_s``) at c + a, c − a, c + a, c − a, 0 < a ≤
    ``presliding_max_um``; ΔP and ΔU are the drift-free combinations of the measured
    position's and the control signal's means over each stretch's second half.
    """
    dt = log.sample_period_s
    cmd, meas, u = log.cmd_mm[:, j], log.meas_mm[:, j], log.u_V[:, j]
    v, _ = commanded_motion(cmd, dt)
    n_min = int(round(settings.presliding_min_dwell_s / dt))
    still = [(s, e) for s, e in _runs(np.abs(v) <= 1e-9) if e - s >= n_min]
    lv = np.array([cmd[(s + e) // 2] for s, e in still])
    mp = np.array([meas[(s + e) // 2:e].mean() for s, e in still])
    mu = np.array([u[(s + e) // 2:e].mean() for s, e in still])
    out = []
    i = 0
    a_max = settings.presliding_max_um * 1e-3
    while i + 4 <= len(still):
        L = lv[i:i + 4]
        a = 0.5 * (L[0] - L[1])
        if (a != 0.0 and abs(a) <= a_max and abs(L[2] - L[0]) < 1e-9 and abs(L[3] - L[1]) < 1e-9):
            w = np.array([1.0, -3.0, 3.0, -1.0]) / 4.0
            sgn = math.copysign(1.0, a)
            out.append((abs(a) * 1e3, sgn * float(w @ mp[i:i + 4]) * 1e3,
                        sgn * float(w @ mu[i:i + 4])))
            i += 4
        else:
            i += 1
    return out


def fit_presliding(swings: list[tuple[float, float, float]], ds_mean_V: float,
                   settings: FitSettings = FitSettings()) -> tuple[float, int]:
    """The pre-sliding travel at the static level (µm) from :func:`reversal_swings`.

    Parameters
    ----------
    swings : list of (amplitude µm, ΔP µm, ΔU V)
    ds_mean_V : float
        Mean static level d̄_s of the axis (V).
    settings : FitSettings

    Returns
    -------
    travel_um, n_used : float, int
        The median of d̄_s·ΔP/ΔU over the reversals in pre-sliding (ΔU below d̄_s) that
        resolve a swing (ΔP ≥ ``presliding_min_um``, ΔU > 0); 0 and 0 when none does (a
        drive rigid at this resolution, or no reversal in the log).
    """
    vals = [ds_mean_V * dp / du for _, dp, du in swings
            if 0.0 < du <= ds_mean_V and dp >= settings.presliding_min_um]
    if not vals:
        return 0.0, 0
    return float(np.median(vals)), len(vals)


# --------------------------------------------------------------------------- driver
def identify_axis(log: IdentLog, machine: Machine, name: str,
                  settings: FitSettings = FitSettings()) -> AxisIdentification:
    """Identify the Stribeck parameters, J and B of one axis.

    Parameters
    ----------
    log : IdentLog
    machine : Machine
        Gives the period, r_g, K_a, K_t, Ω_ω and the limits (the prior values of J, B and
        friction are not used).
    name : str
    settings : FitSettings

    Returns
    -------
    AxisIdentification

    Raises
    ------
    LogFileError
        If the log lacks what the fit needs (see :func:`check_axis_log`), settled speeds in
        either direction or acceleration phases.
    """
    j = AXIS_NAMES.index(name)
    ax = machine.axes[j]
    src = log.source or "<log>"
    if not log.present[j]:
        raise LogFileError(f"{src}: no columns for axis {name} "
                           f"({name.lower()}_cmd_mm, {name.lower()}_meas_mm, {name.lower()}_u_V)")
    check_axis_log(log, j, settings)
    rg = ax.servo.rg_mm_per_rad
    KaKt = ax.servo.Ka_A_per_V * ax.servo.Kt_Nm_per_A
    a_lim = min(ax.limits.acceleration_mm_s2, machine.motion.acceleration_max_mm_s2)
    w0 = ax.friction.omega_zero_rad_s
    pts = steady_points(log, j, rg, a_lim, w0, settings)
    ok = pts.settled
    if not ok.any():
        detail = (f"; {len(pts.why)} cruise(s) rejected, e.g. {pts.why[0]}" if pts.why
                  else f"; no constant-speed stretch of at least {settings.min_cruise_s:g} s")
        raise LogFileError(f"{src}: axis {name}: no settled speeds{detail} (the log lacks the "
                           f"constant-velocity passes of 'postproc identify --plan')")
    for sgn, word in ((1, "positive"), (-1, "negative")):
        k = int(np.sum(ok & (np.sign(pts.omega_rad_s) == sgn)))
        if k < settings.min_points:
            raise LogFileError(f"{src}: axis {name}: only {k} settled speed(s) in the {word} "
                               f"direction; the Stribeck fit needs at least "
                               f"{settings.min_points} (the log is too short or the passes did "
                               f"not settle)")
        slow = ok & (np.sign(pts.omega_rad_s) == sgn) & (
            np.abs(pts.omega_rad_s) < settings.slow_factor * w0)
        if int(slow.sum()) < settings.min_slow_points:
            raise LogFileError(
                f"{src}: axis {name}: only {int(slow.sum())} settled speed(s) below "
                f"{settings.slow_factor * w0:g} rad/s in the {word} direction; the Stribeck "
                f"decay (Ω₁, Ω₂) needs at least {settings.min_slow_points} (the slow passes "
                f"are missing or did not settle: stick-slip?)")
    fit = fit_stribeck(pts.omega_rad_s[ok], pts.u_V[ok], pts.sigma_u_V[ok],
                       settings.sigma_floor_V)
    (dsp, dcp, o1p, o2p), (dsn, dcn, o1n, o2n) = fit.params
    friction = StribeckParams(ds_pos_V=dsp, ds_neg_V=-dsn, dc_pos_V=dcp, dc_neg_V=-dcn,
                              omega_zero_rad_s=w0, omega1_pos_rad_s=o1p, omega1_neg_rad_s=-o1n,
                              omega2_pos_rad_s=o2p, omega2_neg_rad_s=-o2n,
                              stick=ax.friction.stick)  # a reading of the model, not fitted
    B = fit.b * KaKt
    sd_p = np.sqrt(np.clip(np.diag(fit.cov_pos), 0, None))
    sd_n = np.sqrt(np.clip(np.diag(fit.cov_neg), 0, None))
    omega_slide = max(3.0 * max(o1p, o2p, o1n, o2n), 5.0 * w0)
    w_max = float(np.max(np.abs(pts.omega_rad_s[ok])))
    notes = []
    if omega_slide > 0.5 * w_max:
        notes.append(f"Stribeck region reaches {omega_slide:.3g} rad/s, near the fastest speed; "
                     f"J uses samples above {0.5 * w_max:.3g} rad/s")
        omega_slide = 0.5 * w_max
    J, sJ, J_rms, n_ramps, B2 = fit_inertia(
        log, j, rg_mm_per_rad=rg, KaKt_Nm_per_V=KaKt, B_kg_m2_per_s=B, friction=friction,
        accel_limit_mm_s2=a_lim, omega_slide_rad_s=omega_slide, settings=settings)
    if not J > 0:
        raise LogFileError(f"{src}: axis {name}: the acceleration phases give J = {J:.3g} kg·m², "
                           f"not positive; check the sign of {name.lower()}_u_V against the "
                           f"position")
    sigma = {"ds_pos_V": sd_p[0], "dc_pos_V": sd_p[1], "omega1_pos_rad_s": sd_p[2],
             "omega2_pos_rad_s": sd_p[3], "ds_neg_V": sd_n[0], "dc_neg_V": sd_n[1],
             "omega1_neg_rad_s": sd_n[2], "omega2_neg_rad_s": sd_n[3],
             "B_kg_m2_per_s": sd_p[4] * KaKt, "J_kg_m2": sJ}
    res = fit.residual_V
    swings = reversal_swings(log, j, settings)
    if swings:
        travel, n_used = fit_presliding(swings, 0.5 * (dsp + dsn), settings)
        travel = min(travel, presliding_max_um(ax, machine.sample_period_s))
        friction = replace(friction, presliding_um=float(f"{travel:.3g}"))
        if n_used == 0:
            notes.append(f"reversal test: the table did not follow {len(swings)} reversal(s) "
                         f"below the static level by {settings.presliding_min_um:g} µm: rigid "
                         "stick (presliding_um 0)")
    return AxisIdentification(
        name=name, friction=friction, J_kg_m2=J, B_kg_m2_per_s=B,
        sigma={k: float(v) for k, v in sigma.items()}, tied=fit.tied, steady=pts,
        steady_residual_rms_V=float(np.sqrt(np.mean(res**2))),
        steady_residual_max_V=float(np.max(np.abs(res))), J_residual_rms_Nm=J_rms,
        n_ramps=n_ramps, B_accel_kg_m2_per_s=B2,
        breakaway_V=breakaway_levels(log, j, w0, rg), notes=tuple(notes),
        reversals=tuple(swings))


def identify(log: IdentLog, machine: Machine, axes: tuple[str, ...] | None = None,
             settings: FitSettings = FitSettings()) -> Identification:
    """Identify every requested axis (default: every axis with columns in the log).

    Parameters
    ----------
    log : IdentLog
    machine : Machine
    axes : tuple of str, optional
    settings : FitSettings

    Returns
    -------
    Identification
    """
    if axes is None:
        axes = tuple(a for j, a in enumerate(AXIS_NAMES) if log.present[j])
    return Identification(machine=machine.name, log=log.source,
                          axes=tuple(identify_axis(log, machine, a, settings) for a in axes))

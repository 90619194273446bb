"""The interpolator: canonical moves -> jerk-limited 1 ms axis references (issue 4).

    Program --geometry.build_segments--> Segments (polyline smoothing, helices, corner
            blends, speed caps incl. the sampled-jerk caps of curvature steps)
            --blocks + profile.lookahead--> boundary speeds (whole program, linear cost)
            --profile.block_phases--> 7-phase S-curve per block (continuous time)
            --sample--> k·Ts --moving_average (FILTER_SAMPLES)--> Trajectory

The paper plans every trajectory with an S-shaped feed profile under 20 mm/s,
200 mm/s², 2000 mm/s³ sampled at 1 kHz (Section 4); those numbers come from the
machine file (``motion``), together with the per-axis limits, which are both applied.

A *block* is a run of consecutive segments with one speed cap and no binding
junction cap inside: the S-curve look-ahead works on blocks (zero path
acceleration at block ends), the geometry on segments. Holds (dwells, program
pauses) are blocks of zero length that keep the position for their duration.
Phase durations are never rounded to samples: samples are taken at exactly
``k·Ts`` from the continuous profile, so nothing drifts.

The jerk limit holds for the *sampled* references: the third difference of position,
``|Δ³P|/Ts³``, stays within J per axis and as a vector (to JUMP_SHARE = 0.2 %). The path
is G1 (tangent-continuous) everywhere, but its curvature steps where a line runs into
an arc, between the blend arcs along a rounded polyline and into and out of every
corner blend; a curvature step Δκ at speed v is an acceleration step v²·Δκ, which a
sampled reference shows as jerk. How those are handled (the choice of this planner):

1. **Pre-smoothing of dense G64 polylines** (``geometry._smooth_polylines``, as
   LinuxCNC's and TwinCAT's CAM-polyline smoothing): the inner vertices of runs of short,
   gently turning G64 lines go onto a local cubic fit, within half the tolerance. This
   removes the curvature noise of the G-code's 4-decimal rounding (±3 % on the circle),
   which would otherwise cost speed at every vertex, and keeps the real curvature.
2. **A moving average of FILTER_SAMPLES (11) samples after interpolation** (the "jerk
   filter" of CNC kernels): it turns every remaining acceleration step into a ramp over
   11 ms, so a step Δa shows as at most Δa/(11·Ts) of jerk instead of 0.75·Δa/Ts, and
   never raises the limits of the plan (an average of values within a bound is within
   it). It leaves the planned path by at most ``geometry.filter_deviation_mm`` =
   A·Ts²·(N²-1)/24 = 1.0 µm, which the blends and the smoothing leave free of the G64
   tolerance. Causal: the references start at rest at the start point and run
   (N-1)·Ts = 10 ms longer; move_index/line follow the window's centre.
3. **Curvature-step speed caps** (``geometry._curvature_step_caps``): within every window
   of the filter (13 samples of path), the speed is capped so that the steps show as at
   most STEP_SHARE·J, and the segments there give up that share of their own jerk
   budget; long lines and arcs next to a step are split so only short transition pieces
   are slowed. Velocity-vector jumps at unblended corners are allowed only
   JUMP_SHARE·J·Ts²; a junction that would need less than STOP_BELOW_MM_S (0.5 mm/s)
   for either is a stop instead (a real corner, a cusp's tiny blend arc).

Chosen over curvature-continuous (clothoid or Bezier) blends because it needs no new
segment type (the evaluation stays one branch-free helix formula), it covers every
curvature step (line into arc, arc into arc, corner blends) with one rule, and on dense
polylines, where most of the time is spent, the smoothed blend arcs already have nearly
continuous curvature. The price: a sharp G64 corner costs about as much as an exact stop,
and the piecewise-constant curvature costs speed in the butterfly's tight loops (a
G2 spline of the polyline would do better there).

What the limits mean (and what the property tests check):

* path speed <= programmed F (rapids: the machine's rapid speed), ``feed_max`` and every
  axis' velocity limit (projected on a line's direction; on curves the smallest axis limit);
* within every segment the acceleration vector has |a| <= A and |jerk| <= J (path limits,
  and per axis through the projection on lines; on curves the split of
  ``geometry._curve_caps``: v <= sqrt(A/√2·ρ), v <= (J·ρ²/3)^⅓);
* the sampled references: |Δ³P|/Ts³ <= J per axis and as a vector, see above;
* the path parameter follows a 7-phase jerk-limited profile per block, with zero
  acceleration at block ends - a block is as long as its speed cap stays the same, so
  speed changes inside a long run are S-curves from plateau to plateau;
* at a junction the planned path passes the programmed point exactly (exact stop, exact
  path, tangent junctions) or within the blend tolerance (G64 corners, smoothed
  vertices); the references are within 1 µm of the planned path (the moving average).

Approximations, stated once: curvature caps of blend arcs are rounded down to a 2 %
grid (``geometry.SPEED_LEVEL_RATIO``), and so are the step caps; an arc whose end radius
differs from its start radius is a spiral parametrised by angle, so its speed is exact
only to O(dr/r); two curvature steps a fraction of a sample apart are bounded to first
order in the speed change between them.

Units: mm, s, mm/s, mm/s², mm/s³.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from postproc.canon import MAX_REFERENCE_SAMPLES, MoveKind, Program, Trajectory
from postproc.errors import GCodeError
from postproc.interp import profile
from postproc.interp.geometry import (FILTER_SAMPLES, KIND_HOLD, Segments, build_segments,
                                      segment_frames, segment_state_at)
from postproc.interp.travel import check_travel
from postproc.config import Machine

EVAL_CHUNK = 16384      # samples per vectorised evaluation call

@dataclass(frozen=True)
class Plan:
    """The continuous-time plan of a program (B blocks, S segments, P = 7·B phases).

    Attributes
    ----------
    segments : Segments
    seg_frames : (S, 4, 3) float64, rows p0, e1, e2, axis of each segment
    seg_block : (S,) int64, block of each segment
    seg_offset_mm : (S,) float64, start of each segment inside its block
    seg_cum_mm : (S,) float64, start of each segment along the whole path
    block_first, block_last : (B,) int64, segment range of each block
    block_length_mm, block_v_cap_mm_s, block_a_mm_s2, block_j_mm_s3 : (B,) float64
    v_boundary_mm_s : (B+1,) float64, speed at each block boundary
    v_peak_mm_s : (B,) float64
    phase_t0_s, phase_dur_s, phase_s0_mm, phase_v0_mm_s, phase_a0_mm_s2, phase_j_mm_s3 : (P,)
    total_time_s : float
    """

    segments: Segments
    seg_frames: np.ndarray
    seg_block: np.ndarray
    seg_offset_mm: np.ndarray
    seg_cum_mm: np.ndarray
    block_first: np.ndarray
    block_last: np.ndarray
    block_length_mm: np.ndarray
    block_v_cap_mm_s: np.ndarray
    block_a_mm_s2: np.ndarray
    block_j_mm_s3: np.ndarray
    v_boundary_mm_s: np.ndarray
    v_peak_mm_s: np.ndarray
    phase_t0_s: np.ndarray
    phase_dur_s: np.ndarray
    phase_s0_mm: np.ndarray
    phase_v0_mm_s: np.ndarray
    phase_a0_mm_s2: np.ndarray
    phase_j_mm_s3: np.ndarray
    total_time_s: float

    @property
    def block_t0_s(self) -> np.ndarray:
        """(B,) start time of every block."""
        return self.phase_t0_s[::profile.N_PHASES]


@dataclass(frozen=True)
class PlanState:
    """The plan evaluated at given times (N times).

    Attributes
    ----------
    position_mm, velocity_mm_s, acceleration_mm_s2 : (N, 3)
    s_mm, v_mm_s, a_mm_s2, j_mm_s3 : (N,) path (block-local arc length) state
    segment, block : (N,) int64
    """

    position_mm: np.ndarray
    velocity_mm_s: np.ndarray
    acceleration_mm_s2: np.ndarray
    s_mm: np.ndarray
    v_mm_s: np.ndarray
    a_mm_s2: np.ndarray
    j_mm_s3: np.ndarray
    segment: np.ndarray
    block: np.ndarray


def build_plan(program: Program, machine: Machine) -> Plan:
    """Geometry, look-ahead and S-curve phases of a whole program.

    Parameters
    ----------
    program : Program
    machine : Machine

    Returns
    -------
    Plan
    """
    seg = build_segments(program, machine)
    n = len(seg)
    if n == 0:
        return _empty_plan(seg)
    hold = seg.kind == KIND_HOLD
    v = seg.v_cap_mm_s
    new = np.ones(n, dtype=bool)
    if n > 1:
        binding = seg.end_cap_mm_s[:-1] < np.minimum(v[:-1], v[1:])
        new[1:] = hold[1:] | hold[:-1] | (v[1:] != v[:-1]) | binding
    first = np.flatnonzero(new)
    last = np.append(first[1:] - 1, n - 1)
    block_of = np.cumsum(new) - 1
    nb = len(first)
    length = np.add.reduceat(seg.length_mm, first)
    is_hold = hold[first]
    v_cap = np.where(is_hold, 0.0, v[first])
    a_blk = np.where(is_hold, 1.0, np.minimum.reduceat(seg.a_cap_mm_s2, first))
    j_blk = np.where(is_hold, 1.0, np.minimum.reduceat(seg.j_cap_mm_s3, first))
    hold_s = np.add.reduceat(seg.hold_s, first)
    cap = np.empty(nb + 1)
    cap[0] = 0.0
    cap[1:] = seg.end_cap_mm_s[last]
    cap[-1] = 0.0
    vb = profile.lookahead(length, v_cap, a_blk, j_blk, cap)
    dur, jerk, vp = profile.block_phases(length, vb[:-1], vb[1:], v_cap, a_blk, j_blk, hold_s)
    s0, v0, a0 = profile.phase_start_states(dur, jerk, vb[:-1])
    block_dur = dur.sum(axis=1)
    block_t0 = np.concatenate([[0.0], np.cumsum(block_dur)[:-1]])
    phase_t0 = block_t0[:, None] + np.concatenate(
        [np.zeros((nb, 1)), np.cumsum(dur, axis=1)[:, :-1]], axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg.length_mm)[:-1]])
    offset = cum - cum[first[block_of]]
    return Plan(segments=seg, seg_frames=segment_frames(seg), seg_block=block_of, seg_offset_mm=offset, seg_cum_mm=cum,
                block_first=first, block_last=last, block_length_mm=length,
                block_v_cap_mm_s=v_cap, block_a_mm_s2=a_blk, block_j_mm_s3=j_blk,
                v_boundary_mm_s=vb, v_peak_mm_s=vp,
                phase_t0_s=phase_t0.ravel(), phase_dur_s=dur.ravel(), phase_s0_mm=s0.ravel(),
                phase_v0_mm_s=v0.ravel(), phase_a0_mm_s2=a0.ravel(),
                phase_j_mm_s3=jerk.ravel(), total_time_s=float(block_dur.sum()))


def _empty_plan(seg: Segments) -> Plan:
    z = np.zeros(0)
    zi = np.zeros(0, np.int64)
    return Plan(segments=seg, seg_frames=np.zeros((0, 4, 3)), seg_block=zi, seg_offset_mm=z, seg_cum_mm=z, block_first=zi,
                block_last=zi, block_length_mm=z, block_v_cap_mm_s=z, block_a_mm_s2=z,
                block_j_mm_s3=z, v_boundary_mm_s=np.zeros(1), v_peak_mm_s=z, phase_t0_s=z,
                phase_dur_s=z, phase_s0_mm=z, phase_v0_mm_s=z, phase_a0_mm_s2=z,
                phase_j_mm_s3=z, total_time_s=0.0)


def evaluate(plan: Plan, t_s: np.ndarray) -> PlanState:
    """The plan's state at arbitrary times, vectorised (no Python loop over samples).

    Parameters
    ----------
    plan : Plan
        Non-empty plan.
    t_s : (N,) ndarray
        Times, any order; those after the end give the final state.

    Returns
    -------
    PlanState
        Axis velocity is ``v·dp/ds``, acceleration ``a·dp/ds + v²·d²p/ds²``.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    idx, s, v, a, j = profile.evaluate_phases(t_s, plan.phase_t0_s, plan.phase_dur_s,
                                              plan.phase_s0_mm, plan.phase_v0_mm_s,
                                              plan.phase_a0_mm_s2, plan.phase_j_mm_s3)
    blk = idx // profile.N_PHASES
    g = plan.seg_cum_mm[plan.block_first[blk]] + s
    k = np.searchsorted(plan.seg_cum_mm, g, side="right") - 1
    k = np.clip(k, plan.block_first[blk], plan.block_last[blk])
    p, vel, acc = _cartesian(plan, k, s, v, a)
    return PlanState(position_mm=p, velocity_mm_s=vel, acceleration_mm_s2=acc, s_mm=s,
                     v_mm_s=v, a_mm_s2=a, j_mm_s3=j, segment=k, block=blk)


def _cartesian(plan: Plan, k, s, v, a):
    sg = plan.segments
    sigma = np.clip(s - plan.seg_offset_mm[k], 0.0, sg.length_mm[k])
    p, dp, d2p = segment_state_at(plan.seg_frames, sg.r0_mm, sg.dr_mm, sg.phi_rad,
                                  sg.length_mm, k, sigma)
    vel = v[:, None] * dp
    acc = a[:, None] * dp + (v * v)[:, None] * d2p
    return p, vel, acc


def sample(plan: Plan, t_s: np.ndarray):
    """Evaluate a non-empty plan on a long, sorted time grid (what :func:`plan` does).

    Same results as :func:`evaluate`, faster: on sorted times the phase and the segment
    of every sample are found in linear time (``profile.sorted_index``), and the geometry
    is evaluated in chunks whose temporaries stay in cache.

    Parameters
    ----------
    plan : Plan
    t_s : (N,) non-decreasing ndarray

    Returns
    -------
    position_mm, velocity_mm_s, acceleration_mm_s2 : (N, 3) ndarray
    segment : (N,) int64
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    n = len(t_s)
    phase = profile.sorted_index(plan.phase_t0_s, t_s)
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    acc = np.empty((n, 3))
    seg = np.empty(n, dtype=np.int64)
    cum = plan.seg_cum_mm
    for i in range(0, n, EVAL_CHUNK):
        sl = slice(i, i + EVAL_CHUNK)
        idx, s, v, a, _ = profile.evaluate_phases(
            t_s[sl], plan.phase_t0_s, plan.phase_dur_s, plan.phase_s0_mm, plan.phase_v0_mm_s,
            plan.phase_a0_mm_s2, plan.phase_j_mm_s3, index=phase[sl])
        blk = idx // profile.N_PHASES
        first, last = plan.block_first[blk], plan.block_last[blk]
        # Arc length along the program never decreases in time (the clip absorbs rounding),
        # so the chunk's segments are one contiguous range of them.
        g = np.maximum.accumulate(cum[first] + s)
        lo = max(int(np.searchsorted(cum, g[0], side="right")) - 1, 0)
        hi = int(np.searchsorted(cum, g[-1], side="right"))
        k = np.clip(lo + profile.sorted_index(cum[lo:hi], g), first, last)
        pos[sl], vel[sl], acc[sl] = _cartesian(plan, k, s, v, a)
        seg[sl] = k
    return pos, vel, acc, seg


def moving_average(x: np.ndarray, n: int, extra_rows: int = 0) -> np.ndarray:
    """Causal mean of the last ``n`` samples of ``x``, which rests before and after.

    Parameters
    ----------
    x : (N, 3) ndarray, starting and ending at rest (first and last rows repeat)
    n : int, window in samples
    extra_rows : int
        Zero rows added after the mean (room for the caller's end hold, so that the
        result is not copied again to make it).

    Returns
    -------
    (N + n - 1 + extra_rows, 3) ndarray: ``y[k] = mean(x[k-n+1 .. k])``, x held at its
    ends, then the zero rows.
    """
    m = len(x)
    total = m + n - 1
    y = np.zeros((total + extra_rows, x.shape[1]))
    # n shifted adds (no running-sum rounding: a rest stays bitwise still), in chunks that
    # stay in cache; each chunk's rows of x held at its ends are made for that chunk only
    # (x with both holds would be another (N, 3) table)
    for c in range(0, total, EVAL_CHUNK):
        e = min(c + EVAL_CHUNK, total)
        # rows c .. e+n-2 of [x[0] × (n-1), x, x[-1] × (n-1)]
        idx = np.clip(np.arange(c, e + n - 1) - (n - 1), 0, m - 1)
        ext = x[idx]
        yc = y[c:e]
        for i in range(n):
            yc += ext[i:i + e - c]
    y[:total] /= n
    return y


def sample_times(total_time_s: float, sample_period_s: float) -> np.ndarray:
    """``k·Ts`` for k = 0 .. ceil(T/Ts): the last sample is at or after the end (at rest)."""
    n = int(math.ceil(total_time_s / sample_period_s - 1e-9)) + 1
    return np.arange(n, dtype=np.float64) * sample_period_s


def reference_samples(total_time_s: float, sample_period_s: float, settle_s: float) -> float:
    """How many samples :func:`plan` makes of a plan lasting ``total_time_s``.

    A float, so that a duration of ``inf`` or ``1e300`` s gives a figure, not an overflow:
    ``ceil(T/Ts) + 1`` samples of the plan, ``FILTER_SAMPLES - 1`` of the moving
    average's tail and ``round(settle_s/Ts)`` of the settling hold.
    """
    n = total_time_s / sample_period_s
    if not math.isfinite(n):
        return math.inf
    return float(math.ceil(n - 1e-9) + 1 + (FILTER_SAMPLES - 1)
                 + round(settle_s / sample_period_s))


def check_size(pl: Plan, program: Program, machine: Machine) -> None:
    """Refuse, before anything is sampled, a plan with more than MAX_REFERENCE_SAMPLES.

    Raises
    ------
    GCodeError
        Naming the line of the longest move or dwell (what makes the program long), the
        program's duration, its number of samples and the limit.
    """
    ts = machine.sample_period_s
    n = reference_samples(pl.total_time_s, ts, machine.motion.settle_s)
    if n <= MAX_REFERENCE_SAMPLES:
        return
    block_s = pl.phase_dur_s.reshape(-1, profile.N_PHASES).sum(axis=1)
    longest = int(np.nanargmax(np.where(np.isfinite(block_s), block_s, np.inf)))
    move = int(pl.segments.move[pl.block_first[longest]])
    line = int(np.asarray(program.line)[move])
    what = "dwell" if pl.block_v_cap_mm_s[longest] == 0.0 else "move"
    raise GCodeError(
        f"the program would last {pl.total_time_s:.6g} s, {n:.4g} samples at "
        f"{ts * 1e3:g} ms, more than the limit of {MAX_REFERENCE_SAMPLES} samples "
        f"({MAX_REFERENCE_SAMPLES * ts / 3600:.3g} h at this period); the longest {what} is "
        f"this line's ({block_s[longest]:.6g} s): check its feed (F) or dwell (P) value",
        program.source, line)


def feed_limit_note(program: Program, machine: Machine) -> str | None:
    """What the planner does silently to feeds above ``motion.feed_max_mm_s``, or None.

    Every G1/G2/G3 is planned at most at the machine's feed limit (``geometry``); a
    program that asks for more (the identification program's fast passes, a post that
    assumes another machine) runs slower than written. Returns a sentence naming how many
    moves, the first one's line and feed, and the limit.
    """
    kind = np.asarray(program.kind)
    feed = np.asarray(program.feed_mm_s, dtype=np.float64)
    limit = machine.motion.feed_max_mm_s
    over = np.flatnonzero(((kind == MoveKind.FEED) | (kind == MoveKind.ARC))
                          & (feed > limit * (1.0 + 1e-9)))
    if not len(over):
        return None
    i = int(over[0])
    return (f"{len(over)} move(s) programmed above motion.feed_max_mm_s = {limit:g} mm/s of "
            f"{machine.name} are planned at that limit, the first at {program.source}:"
            f"{int(program.line[i])} (F{feed[i] * 60:g} mm/min = {feed[i]:.4g} mm/s); raise "
            "the limit in the machine file if the program must run as written")


def plan(program: Program, machine: Machine) -> Trajectory:
    """Plan and sample a program: the 1 ms axis references the compensation is computed for.

    Parameters
    ----------
    program : Program
        Canonical moves, mm and mm/s.
    machine : Machine
        ``motion`` path limits (feed, acceleration, jerk, rapid speed, blend tolerance),
        per-axis limits and ``sample_period_s``.

    Returns
    -------
    Trajectory
        ``t_s (N,)`` = k·Ts, ``position_mm``, ``velocity_mm_s``, ``acceleration_mm_s2``
        ``(N, 3)``, ``move_index`` and ``line`` ``(N,)``. Starts and ends at rest; the
        last ``machine.motion.settle_s`` hold the end point (``move_index`` -1). The
        plan sampled at k·Ts and averaged over FILTER_SAMPLES periods (module docstring):
        ``|Δ³P|/Ts³`` within the jerk limits, within 1 µm of the planned path.

    Raises
    ------
    GCodeError
        A move or arc leaves an axis' travel (:func:`postproc.interp.travel.check_travel`),
        or the references would have more than ``canon.MAX_REFERENCE_SAMPLES`` samples
        (:func:`check_size`, before anything is allocated for them).
    """
    check_travel(program, machine)      # soft limits first: refuse, naming the line
    ts = machine.sample_period_s
    pl = build_plan(program, machine)
    if len(pl.block_first) == 0:
        start = (np.asarray(program.start_mm[:1], dtype=np.float64) if len(program)
                 else np.zeros((1, 3)))
        z = np.zeros((1, 3))
        return Trajectory(t_s=np.zeros(1), position_mm=start.reshape(1, 3).copy(),
                          velocity_mm_s=z, acceleration_mm_s2=z.copy(),
                          move_index=np.full(1, -1, np.int64), line=np.zeros(1, np.int64),
                          sample_period_s=ts, source=program.source)
    check_size(pl, program, machine)
    t = sample_times(pl.total_time_s, ts)
    pos, vel, acc, seg = sample(pl, t)
    # Moving average after interpolation: spreads what is left of the acceleration steps
    # over FILTER_SAMPLES periods (geometry._curvature_step_caps plans for it), costing at
    # most geometry.filter_deviation_mm of path. Causal, so the start stays at rest; the
    # labels follow the window's centre.
    # Hold the end point for motion.settle_s: the drives are still settling when the
    # path ends, and the compensation must be able to ramp back to zero within |Δu_c| ≤ Δū.
    # Each table is filtered into its final size (the hold's rows: the last point, zero
    # speed and acceleration) and replaces its input at once: one (N, 3) table more at a time.
    n_tail = int(round(machine.motion.settle_s / ts))
    pos = moving_average(pos, FILTER_SAMPLES, n_tail)
    n = len(pos) - n_tail
    pos[n:] = pos[n - 1]
    vel = moving_average(vel, FILTER_SAMPLES, n_tail)
    acc = moving_average(acc, FILTER_SAMPLES, n_tail)
    lag = (FILTER_SAMPLES - 1) // 2
    seg = seg[np.clip(np.arange(n) - lag, 0, len(seg) - 1)]
    t = np.arange(n + n_tail, dtype=np.float64) * ts
    move = np.full(n + n_tail, -1, np.int64)
    move[:n] = pl.segments.move[seg]
    del seg
    line = np.zeros(n + n_tail, np.int64)                       # no move, no line in the hold
    line[:n] = np.asarray(program.line, dtype=np.int64)[move[:n]]
    return Trajectory(t_s=t, position_mm=pos, velocity_mm_s=vel, acceleration_mm_s2=acc,
                      move_index=move, line=line, sample_period_s=ts, source=program.source)

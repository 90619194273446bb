"""Planner invariants on random programs (hypothesis), and known cases with analytic answers."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from postproc.canon import Blend, MoveKind, Plane
from postproc.interp.geometry import KIND_BLEND, PLANE_AXES, segment_state
from tests.support.programs import ProgramBuilder
from postproc.interp.geometry import (FILTER_SAMPLES, JUMP_SHARE, STEP_SHARE,
                                      filter_deviation_mm)
from postproc.interp.planner import build_plan, evaluate, moving_average, plan
from postproc.config import load_machine

ROOT = Path(__file__).resolve().parents[2]
MILL = load_machine(ROOT / "machines" / "mill.yaml")
# The same machine without the settling hold after the last move: motion only.
MILL_NO_TAIL = dataclasses.replace(MILL, motion=dataclasses.replace(MILL.motion, settle_s=0.0))
# The same machine with travel wide enough for any random program (soft limits are tested
# in tests/interp/test_travel.py).
MILL_WIDE = dataclasses.replace(MILL, axes=tuple(
    dataclasses.replace(a, limits=dataclasses.replace(a.limits, travel_min_mm=-1e4,
                                                      travel_max_mm=1e4)) for a in MILL.axes))
A_PATH = MILL.motion.acceleration_max_mm_s2
J_PATH = MILL.motion.jerk_max_mm_s3
REL = 1e-9


# --------------------------------------------------------------------------- random programs
@st.composite
def programs(draw):
    blend = draw(st.sampled_from([Blend.CONTINUOUS, Blend.CONTINUOUS, Blend.EXACT_PATH,
                                  Blend.EXACT_STOP]))
    tol = draw(st.sampled_from([math.nan, 0.0, 0.005, 0.05, 0.5]))
    b = ProgramBuilder(start_mm=(0.0, 0.0, 0.0), feed_mm_s=draw(st.floats(1.0, 40.0)),
                       blend=blend, tolerance_mm=tol)
    for _ in range(draw(st.integers(1, 7))):
        if draw(st.booleans()):
            d = draw(st.tuples(*[st.floats(-30.0, 30.0)] * 3))
            if draw(st.booleans()):      # many programs are planar
                d = (d[0], d[1], 0.0)
            if draw(st.integers(0, 3)) == 0:  # short moves that never reach cruise
                d = tuple(0.004 * c for c in d)
            if np.linalg.norm(d) < 1e-3:
                continue
            b.line(b.pos + np.array(d), feed_mm_s=draw(st.floats(1.0, 40.0)))
        else:
            plane = draw(st.sampled_from(list(Plane)))
            ia, ib, inn = PLANE_AXES[int(plane)]
            r = draw(st.floats(0.3, 25.0))
            alpha = draw(st.floats(0.0, 2 * math.pi))
            sweep = draw(st.floats(0.05, 3 * math.pi))
            cw = draw(st.booleans())
            h = draw(st.sampled_from([0.0, 0.0, 2.0, -5.0]))
            c = b.pos.copy()
            c[ia] -= r * math.cos(alpha)
            c[ib] -= r * math.sin(alpha)
            beta = alpha - sweep if cw else alpha + sweep
            end = c.copy()
            end[ia] += r * math.cos(beta)
            end[ib] += r * math.sin(beta)
            end[inn] = b.pos[inn] + h
            turns = 2 if sweep > 2 * math.pi else 1
            b.arc(end, c, cw=cw, plane=plane, turns=turns)
        if draw(st.integers(0, 9)) == 0:
            b.dwell(draw(st.sampled_from([0.0, 0.013])))
        if draw(st.integers(0, 9)) == 0:
            b.rapid(b.pos + np.array([0.0, 0.0, 3.0]))
    if not len(b.out):
        b.line((5.0, 0.0, 0.0))
    return b.build()


def _dense_times(pl, n_grid=4000):
    t0 = pl.phase_t0_s
    ends = t0 + pl.phase_dur_s
    grid = np.linspace(0.0, pl.total_time_s, n_grid)
    mids = t0 + 0.5 * pl.phase_dur_s
    return np.unique(np.concatenate([grid, t0, ends, mids, np.nextafter(ends, -np.inf)]))


def _tolerance(program, k):
    t = program.blend_tolerance_mm[k]
    return MILL.motion.blend_tolerance_mm if not np.isfinite(t) else t


def _dist_to_segment(p, a, b):
    d = b - a
    u = np.clip(((p - a) @ d) / max(d @ d, 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[:, None] * d), axis=1)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs())
def test_random_programs_respect_limits_geometry_and_rest(program):
    pl = build_plan(program, MILL)
    sg = pl.segments
    t = _dense_times(pl)
    s = evaluate(pl, t)
    mv = sg.move[s.segment]
    kind = program.kind[mv]
    # ---- speed: programmed F (or rapid), feed_max, per-axis velocity limits
    f = np.where(kind == MoveKind.RAPID, MILL.motion.rapid_mm_s,
                 np.minimum(program.feed_mm_s[mv], MILL.motion.feed_max_mm_s))
    f = np.where(kind == MoveKind.DWELL, 0.0, f)
    speed = np.linalg.norm(s.velocity_mm_s, axis=1)
    assert (speed <= f * (1 + REL) + 1e-12).all()
    for i, ax in enumerate(MILL.axes):
        assert (np.abs(s.velocity_mm_s[:, i]) <= ax.limits.velocity_mm_s * (1 + REL)).all()
        assert (np.abs(s.acceleration_mm_s2[:, i])
                <= ax.limits.acceleration_mm_s2 * (1 + REL)).all()
    # ---- path acceleration and jerk, and the Cartesian acceleration vector
    assert (np.abs(s.a_mm_s2) <= A_PATH * (1 + REL)).all()
    assert (np.abs(s.j_mm_s3) <= J_PATH * (1 + REL)).all()
    assert (np.linalg.norm(s.acceleration_mm_s2, axis=1) <= A_PATH * (1 + REL) + 1e-9).all()
    assert (s.v_mm_s >= -1e-9).all()
    # Cartesian jerk by central difference inside one phase and one segment.
    h = 1e-6
    tm, tp = evaluate(pl, t - h), evaluate(pl, t + h)
    phase = np.searchsorted(pl.phase_t0_s, t, side="right")
    same = ((np.searchsorted(pl.phase_t0_s, t - h, side="right") == phase)
            & (np.searchsorted(pl.phase_t0_s, t + h, side="right") == phase)
            & (tm.segment == s.segment) & (tp.segment == s.segment))
    jerk = (tp.acceleration_mm_s2 - tm.acceleration_mm_s2) / (2 * h)
    assert (np.linalg.norm(jerk[same], axis=1) <= J_PATH * (1 + 1e-4) + 1e-3).all()
    # ---- the chain of segments is continuous, and each block covers its whole length
    zero = np.zeros(len(sg))
    pa, _, _ = segment_state(sg.p0_mm, sg.e1, sg.e2, sg.axis_mm, sg.r0_mm, sg.dr_mm,
                             sg.phi_rad, sg.length_mm, zero)
    pb, _, _ = segment_state(sg.p0_mm, sg.e1, sg.e2, sg.axis_mm, sg.r0_mm, sg.dr_mm,
                             sg.phi_rad, sg.length_mm, sg.length_mm)
    assert np.abs(pb[:-1] - pa[1:]).max(initial=0) <= 1e-9
    t_end = pl.block_t0_s + pl.phase_dur_s.reshape(-1, 7).sum(axis=1)
    lasting = t_end > pl.block_t0_s
    se = evaluate(pl, np.nextafter(t_end, -np.inf)[lasting])
    np.testing.assert_allclose(se.s_mm, pl.block_length_mm[lasting], rtol=0, atol=1e-9)
    # ---- every programmed end point: exactly (1e-9) unless the corner is blended
    moving = np.unique(sg.move[sg.length_mm > 0])
    for k in moving:
        last = np.flatnonzero(sg.move == k)[-1]
        d = np.linalg.norm(pb[last] - program.end_mm[k])
        if sg.kind[last] == KIND_BLEND:
            assert d <= _tolerance(program, k) * (1 + REL) + 1e-12
        elif program.kind[k] != MoveKind.DWELL:
            assert d <= 1e-9, (k, d)
    # Exact stops: at rest on the end point.
    stops = np.flatnonzero(pl.v_boundary_mm_s[1:-1] == 0.0)
    if len(stops):
        ss = evaluate(pl, pl.block_t0_s[stops + 1])
        assert np.abs(ss.velocity_mm_s).max() <= 1e-9
    es = (program.blend == Blend.EXACT_STOP) & (program.kind != MoveKind.DWELL)
    for k in np.flatnonzero(es):
        if k in moving:
            last = np.flatnonzero(sg.move == k)[-1]
            tb = pl.block_t0_s[pl.seg_block[last]] + pl.phase_dur_s.reshape(-1, 7)[
                pl.seg_block[last]].sum()
            at = evaluate(pl, np.array([tb]))
            assert np.linalg.norm(at.position_mm[0] - program.end_mm[k]) <= 1e-9
            assert abs(at.v_mm_s[0]) <= 1e-9
    # ---- the path never leaves the programmed geometry by more than the tolerance
    pos = s.position_mm
    for k in moving:
        on = (mv == k)
        body = on & (sg.kind[s.segment] != KIND_BLEND)
        if program.kind[k] == MoveKind.ARC:
            ia, ib, inn = PLANE_AXES[int(program.plane[k])]
            c = program.center_mm[k]
            rad = np.hypot(pos[body, ia] - c[ia], pos[body, ib] - c[ib])
            r = np.hypot(program.start_mm[k, ia] - c[ia], program.start_mm[k, ib] - c[ib])
            assert np.abs(rad - r).max(initial=0) <= 1e-9
        else:
            dist = _dist_to_segment(pos[body], program.start_mm[k], program.end_mm[k])
            assert dist.max(initial=0) <= 1e-9
        bl = on & (sg.kind[s.segment] == KIND_BLEND)
        if bl.any():
            # A blend half belongs to one of the two lines of its corner.
            cands = [j for j in (k - 1, k, k + 1) if 0 <= j < len(program)
                     and program.kind[j] == MoveKind.FEED]
            dist = np.min([_dist_to_segment(pos[bl], program.start_mm[j], program.end_mm[j])
                           for j in cands], axis=0)
            tol = max(_tolerance(program, j) for j in cands)
            assert dist.max() <= tol * (1 + REL) + 1e-12
    # ---- junctions: velocity jump <= A·Ts; acceleration step <= J·Ts between programmed
    # (non-blend) segments that are long enough to be seen within a period
    _check_junctions(pl)
    # ---- sampled trajectory: exact clock, starts and ends at rest on the program's ends
    tr = plan(program, MILL_WIDE)
    np.testing.assert_array_equal(tr.t_s, np.arange(len(tr)) * MILL.sample_period_s)
    # the motion, then motion.settle_s holding the end point (move_index -1)
    n_tail = int(round(MILL.motion.settle_s / MILL.sample_period_s))
    assert n_tail > 0 and np.all(tr.move_index[-n_tail:] == -1)
    # the moving average (FILTER_SAMPLES) ends FILTER_SAMPLES - 1 periods after the plan
    last = len(tr) - 1 - n_tail
    t_end = tr.t_s[last] - (FILTER_SAMPLES - 1) * MILL.sample_period_s
    assert t_end >= pl.total_time_s - 1e-12 > t_end - MILL.sample_period_s - 1e-12
    # the filtered reference stays within filter_deviation_mm of the planned path
    lag = (FILTER_SAMPLES - 1) // 2
    raw = evaluate(pl, np.clip(tr.t_s - lag * MILL.sample_period_s, 0.0, None)).position_mm
    assert np.linalg.norm(tr.position_mm - raw, axis=1).max() <= filter_deviation_mm(MILL) * (1 + 1e-6) + 1e-12
    for i in (0, last, -1):
        assert np.abs(tr.velocity_mm_s[i]).max() <= 1e-9
        assert np.abs(tr.acceleration_mm_s2[i]).max() <= 1e-9
    np.testing.assert_allclose(tr.position_mm[0], program.start_mm[0], atol=1e-9)
    np.testing.assert_allclose(tr.position_mm[last:], np.repeat(program.end_mm[-1:], n_tail + 1, 0),
                               atol=1e-9)
    np.testing.assert_array_equal(tr.line[:last + 1], program.line[tr.move_index[:last + 1]])
    assert np.all(tr.line[last + 1:] == 0)          # the hold belongs to no line
    # ---- the sampled reference itself is jerk-limited: third difference, per axis and path
    assert_sampled_jerk_limited(tr)


SAMPLED_JERK_TOL = 0.01      # the velocity-jump share (geometry.JUMP_SHARE) and rounding


def assert_sampled_jerk_limited(tr, machine=MILL):
    """|Δ³P|/Ts³ <= J·(1 + tol) per axis (axis limit) and as a vector (path limit)."""
    ts = tr.sample_period_s
    d3 = np.diff(tr.position_mm, n=3, axis=0) / ts**3
    for i, ax in enumerate(machine.axes):
        worst = np.abs(d3[:, i]).max(initial=0.0)
        assert worst <= ax.limits.jerk_mm_s3 * (1 + SAMPLED_JERK_TOL), (ax.name, worst)
    worst = np.linalg.norm(d3, axis=1).max(initial=0.0)
    assert worst <= machine.motion.jerk_max_mm_s3 * (1 + SAMPLED_JERK_TOL), worst


def _check_junctions(pl):
    sg = pl.segments
    n = len(sg)
    if n < 2:
        return
    i = np.arange(n - 1)
    b = pl.seg_block[i]
    target = pl.seg_offset_mm[i] + sg.length_mm[i]        # block-local arc length of the end
    dur = pl.phase_dur_s.reshape(-1, 7).sum(axis=1)
    lo, hi = pl.block_t0_s[b].copy(), pl.block_t0_s[b] + dur[b]
    for _ in range(70):                                     # the time each segment ends
        mid = 0.5 * (lo + hi)
        below = evaluate(pl, mid).s_mm < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    v = evaluate(pl, hi).v_mm_s
    args = (sg.p0_mm, sg.e1, sg.e2, sg.axis_mm, sg.r0_mm, sg.dr_mm, sg.phi_rad, sg.length_mm)
    _, t0, k0 = segment_state(*args, np.zeros(n))
    _, t1, k1 = segment_state(*args, sg.length_mm)
    a0 = min(A_PATH, min(ax.limits.acceleration_mm_s2 for ax in MILL.axes))
    j0 = min(J_PATH, min(ax.limits.jerk_mm_s3 for ax in MILL.axes))
    ts = MILL.sample_period_s
    jump = v * np.linalg.norm(t1[:-1] - t0[1:], axis=1)
    jump_max = JUMP_SHARE * j0 * ts * ts          # what the sampled jerk may show of it
    assert (jump <= jump_max * (1 + 1e-6) + 1e-12).all(), jump.max()
    seen = sg.length_mm >= sg.v_cap_mm_s * ts
    prog = (sg.kind[:-1] != KIND_BLEND) & (sg.kind[1:] != KIND_BLEND) & seen[:-1] & seen[1:]
    step = v**2 * np.linalg.norm(k1[:-1] - k0[1:], axis=1)
    # v²·Δκ spread over the moving average uses at most STEP_SHARE of J
    assert (step[prog] <= STEP_SHARE * j0 * FILTER_SAMPLES * ts * (1 + 1e-6) + 1e-9).all()


# --------------------------------------------------------------------------- known cases
def _scurve_rest_to_rest(t, length, v, a, j):
    """The closed form of samples/make_circle3d_ref.py on main (dv = a²/j exactly)."""
    tj = a / j
    phases = [(tj, j), (tj, -j), ((length - 2 * v * tj) / v, 0.0), (tj, -j), (tj, j)]
    s = np.zeros_like(t)
    t0, s0, v0, a0 = 0.0, 0.0, 0.0, 0.0
    for dur, jj in phases:
        m = (t >= t0) & (t < t0 + dur)
        tau = t[m] - t0
        s[m] = s0 + v0 * tau + a0 * tau**2 / 2 + jj * tau**3 / 6
        s0, v0, a0 = (s0 + v0 * dur + a0 * dur**2 / 2 + jj * dur**3 / 6,
                      v0 + a0 * dur + jj * dur**2 / 2, a0 + jj * dur)
        t0 += dur
    s[t >= t0] = length
    return s, t0


def test_single_line_is_the_papers_s_curve():
    length = 2 * math.pi * 20.0
    u = np.array([1.0, 0.0, 0.0])      # along X: no axis projection tightens the limits
    b = ProgramBuilder(feed_mm_s=20.0)
    b.line(length * u)
    tr = plan(b.build(), MILL_NO_TAIL)
    s_ref, total = _scurve_rest_to_rest(tr.t_s[:len(tr) - FILTER_SAMPLES + 1], length, 20.0,
                                        A_PATH, J_PATH)
    s_ref = moving_average(s_ref[:, None], FILTER_SAMPLES)[:, 0]   # the filter after it
    assert total == pytest.approx(length / 20.0 + 0.2)
    np.testing.assert_allclose(tr.position_mm[:, 0], s_ref, atol=1e-9)
    assert len(tr) == math.ceil(total / 1e-3) + FILTER_SAMPLES


def _polyline_circle(n, radius=20.0, feed=20.0):
    tilt = math.pi / 4
    th = np.linspace(0.0, 2 * math.pi, n + 1)
    pts = np.column_stack([radius * np.cos(th), radius * np.sin(th) * math.cos(tilt),
                           radius * np.sin(th) * math.sin(tilt)])
    b = ProgramBuilder(start_mm=pts[0], feed_mm_s=feed)
    for p in pts[1:]:
        b.line(p)
    return b.build()


def test_dense_polyline_flows_without_stopping():
    prog = _polyline_circle(400)
    pl = build_plan(prog, MILL)
    tr = plan(prog, MILL_NO_TAIL)
    speed = np.linalg.norm(tr.velocity_mm_s, axis=1)
    cruise = (tr.t_s > 0.5) & (tr.t_s < tr.t_s[-1] - 0.5)
    assert speed[cruise].min() > 19.9
    # One block, plus the short transition pieces where the first and last line step
    # into their blend arcs (curvature 0 -> 1/R, see geometry._curvature_step_caps).
    assert len(pl.block_first) <= 5
    # + 0.4 s: the first and last line step into their blend arcs at ~10 mm/s
    assert pl.total_time_s < 2 * math.pi * 20 / 20 + 0.2 + 0.4


def test_exact_stop_stops_at_every_corner_and_g64_does_not():
    def square(blend):
        b = ProgramBuilder(blend=blend, tolerance_mm=0.5)
        for p in [(10, 0, 0), (10, 10, 0), (0, 10, 0), (0, 0, 0)]:
            b.line(p)
        return build_plan(b.build(), MILL)
    stop = square(Blend.EXACT_STOP)
    assert (stop.v_boundary_mm_s == 0).sum() == 5          # start, 3 corners, end
    g64 = square(Blend.CONTINUOUS)
    # No time comparison with the exact stop: a blend arc's curvature step (0 -> 1/R) must
    # be passed slowly enough for the sampled jerk, which at a sharp corner costs about
    # what a stop does (circular blends; a clothoid blend would not need it).
    inner = g64.v_boundary_mm_s[1:-1]
    assert (inner > 0).all()
    # 90° corner within 0.5 mm: radius 0.5/(√2-1) mm, speed (J ρ² / 3)^(1/3) at most.
    rho = 0.5 / (math.sqrt(2) - 1)
    assert inner.max() <= (J_PATH * rho**2 / 3) ** (1 / 3) * (1 + 1e-9)


def test_tangent_arcs_do_not_dip_and_full_circle_length():
    b = ProgramBuilder(start_mm=(10.0, 0.0, 0.0), feed_mm_s=20.0)
    b.arc((-10.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    b.arc((10.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    pl = build_plan(b.build(), MILL)
    assert len(pl.block_first) == 1
    np.testing.assert_allclose(pl.block_length_mm[0], 2 * math.pi * 10, rtol=1e-12)
    b.arc((10.0, 0.0, -3.0), (0.0, 0.0, 0.0), turns=2)   # helix, two full turns
    pl = build_plan(b.build(), MILL)
    # The helix leaves the plane at atan(3/(4π·10)): not tangent, so a stop before it
    # (JUMP_SHARE·J·Ts²/θ, what the sampled jerk allows of a velocity jump, is below
    # geometry.STOP_BELOW_MM_S).
    first_helix = pl.seg_block[np.flatnonzero(pl.segments.move == 2)[0]]
    assert pl.v_boundary_mm_s[first_helix] == 0.0
    np.testing.assert_allclose(pl.segments.length_mm[pl.segments.move == 2].sum(),
                               math.hypot(4 * math.pi * 10, 3.0), rtol=1e-12)


def test_dwell_holds_position_and_rapid_uses_rapid_speed():
    b = ProgramBuilder(feed_mm_s=10.0)
    b.line((5.0, 0.0, 0.0))
    b.dwell(0.25)
    b.rapid((5.0, 0.0, 40.0))
    prog = b.build()
    tr = plan(prog, MILL)
    on_dwell = tr.move_index == 1
    assert on_dwell.sum() in (250, 251)
    # exact once the moving average's window is inside the dwell
    lag = (FILTER_SAMPLES - 1) // 2
    on_dwell[np.flatnonzero(on_dwell)[:lag]] = False
    on_dwell[np.flatnonzero(on_dwell)[-lag:]] = False
    np.testing.assert_allclose(tr.position_mm[on_dwell], [[5.0, 0.0, 0.0]] * on_dwell.sum(),
                               atol=1e-12)
    assert np.abs(tr.velocity_mm_s[on_dwell]).max() == 0.0
    rapid_speed = np.linalg.norm(tr.velocity_mm_s[tr.move_index == 2], axis=1).max()
    assert rapid_speed == pytest.approx(MILL.motion.rapid_mm_s)
    np.testing.assert_array_equal(np.unique(tr.line[tr.move_index >= 0]), [1, 2, 3])


def test_short_segments_never_reach_cruise_and_end_speed_is_lowered():
    b = ProgramBuilder(feed_mm_s=20.0, blend=Blend.EXACT_PATH)
    for k in range(1, 6):
        b.line((0.02 * k, 0.0, 0.0))         # collinear 0.02 mm moves: no corner at all
    pl = build_plan(b.build(), MILL)
    assert len(pl.block_first) == 1
    assert pl.v_peak_mm_s.max() < 20.0
    tr = plan(b.build(), MILL)
    assert np.linalg.norm(tr.velocity_mm_s, axis=1).max() <= pl.v_peak_mm_s.max() * (1 + REL)


def test_feed_move_without_feed_is_an_input_error():
    from postproc.errors import GCodeError
    b = ProgramBuilder(feed_mm_s=0.0, source="part.nc")
    b.line((1.0, 0.0, 0.0))
    with pytest.raises(GCodeError, match="part.nc:1"):
        plan(b.build(), MILL)


def test_empty_program():
    tr = plan(ProgramBuilder().build(), MILL)
    assert len(tr) == 1 and tr.move_index[0] == -1


# --------------------------------------------------------------------------- slow reference
def _state_reference(pl, t):
    """One time at a time, the obvious way: find the block by walking the phases, integrate
    the cubic, walk the segments to the arc length, evaluate the helix with math."""
    sg = pl.segments
    n_blocks = len(pl.block_first)
    dur = pl.phase_dur_s.reshape(n_blocks, 7)
    jerk = pl.phase_j_mm_s3.reshape(n_blocks, 7)
    t_block = 0.0
    for b in range(n_blocks):
        if t < t_block + dur[b].sum() or b == n_blocks - 1:
            break
        t_block += dur[b].sum()
    s, v, a, tau = 0.0, pl.v_boundary_mm_s[b], 0.0, t - t_block
    for d, j in zip(dur[b], jerk[b]):
        dt = min(max(tau, 0.0), d)
        s, v, a = s + v * dt + a * dt**2 / 2 + j * dt**3 / 6, v + a * dt + j * dt**2 / 2, a + j * dt
        tau -= d
    k = pl.block_first[b]
    rest = s
    while k < pl.block_last[b] and rest > sg.length_mm[k]:
        rest -= sg.length_mm[k]
        k += 1
    L = sg.length_mm[k]
    sigma = min(max(rest, 0.0), L)
    u = sigma / L if L > 0 else 0.0
    phi = sg.phi_rad[k] * u
    r = sg.r0_mm[k] + sg.dr_mm[k] * u
    centre = sg.p0_mm[k] - sg.r0_mm[k] * sg.e1[k]
    p = (centre + r * (math.cos(phi) * sg.e1[k] + math.sin(phi) * sg.e2[k])
         + u * sg.axis_mm[k])
    return p, s, v, a


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs())
def test_vectorised_evaluation_matches_slow_reference(program):
    pl = build_plan(program, MILL)
    t = np.linspace(0.0, pl.total_time_s, 97)
    st = evaluate(pl, t)
    for i, ti in enumerate(t):
        p, s, v, a = _state_reference(pl, ti)
        np.testing.assert_allclose(st.position_mm[i], p, atol=1e-8)
        assert st.v_mm_s[i] == pytest.approx(v, abs=1e-9)
        assert st.a_mm_s2[i] == pytest.approx(a, abs=1e-7)
    # The fast geometry kernel against the readable one.
    from postproc.interp.geometry import segment_state_at
    sg = pl.segments
    k = st.segment
    sigma = np.clip(st.s_mm - pl.seg_offset_mm[k], 0.0, sg.length_mm[k])
    slow = segment_state(sg.p0_mm[k], sg.e1[k], sg.e2[k], sg.axis_mm[k], sg.r0_mm[k],
                         sg.dr_mm[k], sg.phi_rad[k], sg.length_mm[k], sigma)
    fast = segment_state_at(pl.seg_frames, sg.r0_mm, sg.dr_mm, sg.phi_rad, sg.length_mm, k,
                            sigma)
    for x, y in zip(slow, fast):
        np.testing.assert_allclose(x, y, atol=1e-10)


def test_arc_with_radius_mismatch_ends_on_the_programmed_point():
    # A CAM post rounds I/J: end radius 10.001 mm against 10 mm at the start.
    b = ProgramBuilder(start_mm=(10.0, 0.0, 0.0), feed_mm_s=20.0, blend=Blend.EXACT_STOP)
    b.arc((0.0, 10.001, 0.0), (0.0, 0.0, 0.0))
    tr = plan(b.build(), MILL)
    np.testing.assert_allclose(tr.position_mm[-1], [0.0, 10.001, 0.0], atol=1e-9)
    r = np.hypot(tr.position_mm[:, 0], tr.position_mm[:, 1])
    dev = filter_deviation_mm(MILL)                  # the moving average after the plan
    assert r.min() >= 10.0 - dev and r.max() <= 10.001 + dev
    speed = np.linalg.norm(tr.velocity_mm_s, axis=1)
    assert speed.max() <= 20.0 * (1 + 1e-4)          # O(dr/r) from the spiral


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs())
def test_sample_equals_evaluate(program):
    from postproc.interp.planner import sample, sample_times
    pl = build_plan(program, MILL)
    t = sample_times(pl.total_time_s, MILL.sample_period_s)
    pos, vel, acc, seg = sample(pl, t)
    st = evaluate(pl, t)
    np.testing.assert_allclose(pos, st.position_mm, atol=1e-9)
    np.testing.assert_allclose(vel, st.velocity_mm_s, atol=1e-9)
    np.testing.assert_allclose(acc, st.acceleration_mm_s2, atol=1e-6)


def test_moving_average_matches_the_obvious_sum():
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.normal(size=(40_000, 3)), axis=0) + 40.0    # three chunks of the filter
    x[:3] = x[0]
    x[-3:] = x[-1]
    n = FILTER_SAMPLES
    ext = np.concatenate([np.repeat(x[:1], n - 1, 0), x, np.repeat(x[-1:], n - 1, 0)])
    slow = np.array([ext[k:k + n].mean(axis=0) for k in range(len(x) + n - 1)])
    fast = moving_average(x, n)
    assert fast.shape == (len(x) + n - 1, 3)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast[0], x[0], rtol=0, atol=1e-12)   # at rest: to one ulp
    # room for the end hold: the same rows bit for bit, then zeros
    held = moving_average(x, n, 7)
    np.testing.assert_array_equal(held[:len(fast)], fast)
    assert held.shape == (len(fast) + 7, 3) and not held[len(fast):].any()

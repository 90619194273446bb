"""The identification program: what each axis does, as G-code and as a reference.

One axis moves at a time, the others wait at their start position. Each axis runs

1. *constant-velocity passes* at a ladder of screw speeds ω, geometric from
   ``omega_min_factor`` × Ω_ω up to ``speed_fraction`` of the axis' velocity limit (a
   geometric ladder is dense near zero speed, where the Stribeck curve of eq. (7)
   bends) plus ``n_fast`` evenly spaced speeds in its upper half (where only Coulomb and
   viscous friction are left: they fix B), each speed once forward and once back, with
   ``settle_s + measure_s`` of cruise (``fast_cruise_s`` and ``fast_repeats`` passes for
   the fast speeds, as far as the travel allows) so the velocity-loop integrator settles
   before the measured part;
2. *acceleration passes*: short moves at the acceleration limit, reaching a speed well
   above the Stribeck region, for J (and a check of B) from the rigid-body eq. (1);
3. *reversals at rest* (pre-sliding, :func:`postproc.identify.fit.fit_presliding`): at
   the start position, for each amplitude a of ``reversal_um`` (µm, far below any
   break-away travel of a stiff drive), steps +a, −a, +a, −a, 0 at a slow feed, each held
   ``reversal_dwell_s``: the drive sticks, the table creeps by its pre-sliding spring, and
   the held control signal against the measured position gives the stiffness.

A ``G4`` dwell follows every pass. Positions stay inside the travel
(``limits.travel_mm`` minus a margin), speeds inside ``min(limits.velocity_mm_s,
motion.rapid_mm_s)``, accelerations and jerks inside the axis and path limits.

The same pass list is written two ways: :func:`write_gcode` (``postproc identify
--plan``) and :func:`plan_reference`, a 1 ms reference built directly with a
rest-to-rest jerk-limited profile per pass, so the identification can be exercised
without the G-code front end and planner.

The fast passes exceed ``motion.feed_max_mm_s`` (the limit of *part* programs: 20 mm/s
would leave Z of the paper's mill at 3 rad/s, where its viscous term is ~4 mV and B
cannot be read). A controller or planner that clamps G1 feeds to that limit must run
the program with it raised to :func:`top_feed_mm_s` (:func:`machine_for_plan` gives
that machine file; the G-code header says so), or the program must be written with
``--max-speed`` at the clamp.

Units: mm, s, mm/s, rad/s; G-code feeds are mm/min (converted here only).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from postproc.canon import Reference
from postproc.errors import InputError
from postproc.config import AXIS_NAMES, Machine, parse_machine

CRUISE = "cruise"
ACCEL = "accel"
REVERSAL = "reversal"

# Rounding of the G-code words; the internal reference uses the rounded values too,
# so both forms describe the same motion.
POS_DECIMALS = 4
FEED_DECIMALS = 3          # mm/min


@dataclass(frozen=True)
class PlanSettings:
    """Knobs of the identification program (defaults suit the paper's mill).

    Attributes
    ----------
    n_speeds : int
        Speeds of the geometric ladder, per direction.
    n_fast : int
        Extra evenly spaced speeds in the upper half of the ladder (for B).
    fast_cruise_s : float
        Cruise time of the speeds in the upper half, where the travel allows.
    fast_repeats : int
        Passes per direction at each speed of the upper half.
    omega_min_factor : float
        Lowest ladder speed as a multiple of the axis' Ω_ω (eq. 7's zero band).
    speed_fraction : float
        Highest ladder speed as a fraction of the axis' speed limit.
    settle_s, measure_s : float
        Cruise time per pass: first the integrator settles, then the steady part
        (the log reader skips the first ``FitSettings.settle_s`` of every cruise).
    dwell_s : float
        G4 after every pass.
    n_accel : int
        Acceleration passes per direction.
    accel_cruise_s : float
        Short cruise inside an acceleration pass.
    margin_fraction : float
        Part of the travel left free at each end.
    speed_cap_mm_s : float or None
        Upper bound on every pass' speed beside the axis limits (see
        :func:`axis_speed_limit_mm_s`).
    reversal_um : tuple of float
        Amplitudes of the reversal test at rest, µm (empty: no reversal test).
    reversal_dwell_s : float
        Hold after each step of the reversal test.
    reversal_feed_mm_s : float
        Feed of its steps.
    """

    n_speeds: int = 20
    n_fast: int = 6
    fast_cruise_s: float = 3.0
    fast_repeats: int = 2
    omega_min_factor: float = 2.0
    speed_fraction: float = 0.9
    settle_s: float = 0.8
    measure_s: float = 0.8
    dwell_s: float = 0.3
    n_accel: int = 4
    accel_cruise_s: float = 0.1
    margin_fraction: float = 0.05
    speed_cap_mm_s: float | None = None
    reversal_um: tuple[float, ...] = (0.2, 0.4, 0.8, 1.6)
    reversal_dwell_s: float = 1.5
    reversal_feed_mm_s: float = 1.0 / 60.0


@dataclass(frozen=True)
class Pass:
    """One single-axis G1 move followed by a dwell."""

    axis: int                 # 0, 1, 2 for X, Y, Z
    kind: str                 # CRUISE, ACCEL or REVERSAL
    start_mm: float
    end_mm: float
    feed_mm_s: float          # programmed speed (already rounded as in the G-code)
    dwell_s: float


@dataclass(frozen=True)
class IdentPlan:
    """The identification program of a machine.

    Attributes
    ----------
    machine : str
    sample_period_s : float
    start_mm : (3,) ndarray, where every axis waits while the others move
    passes : tuple of Pass, in execution order
    speeds_rad_s : dict axis name -> (n,) ndarray, the ladder of screw speeds
    acceleration_mm_s2, jerk_mm_s3 : (3,) ndarray, the limits the passes are planned with
    """

    machine: str
    sample_period_s: float
    start_mm: np.ndarray
    passes: tuple[Pass, ...]
    speeds_rad_s: dict[str, np.ndarray]
    acceleration_mm_s2: np.ndarray
    jerk_mm_s3: np.ndarray


def _round_pos(x: float) -> float:
    return round(x, POS_DECIMALS)


def _round_feed(v_mm_s: float) -> float:
    return round(v_mm_s * 60.0, FEED_DECIMALS) / 60.0


def axis_speed_limit_mm_s(machine: Machine, axis: int, cap_mm_s: float | None = None) -> float:
    """Highest single-axis G1 speed the identification may use (mm/s).

    The axis limit, the rapid speed as a safety cap, and ``cap_mm_s`` if given.
    ``motion.feed_max_mm_s`` is the limit of *part* programs and is deliberately not
    applied: the viscous slope (B) needs speeds well above the Stribeck region (Z of the
    paper's mill reaches only 3 rad/s at 20 mm/s). Give it as ``cap_mm_s`` if the
    controller clamps every G1 to it.
    """
    a = machine.axes[axis]
    v = min(a.limits.velocity_mm_s, machine.motion.rapid_mm_s)
    return v if cap_mm_s is None else min(v, cap_mm_s)


def make_plan(machine: Machine, settings: PlanSettings = PlanSettings(),
              axes: tuple[str, ...] = AXIS_NAMES) -> IdentPlan:
    """Build the identification passes of ``axes`` within the machine's limits.

    Parameters
    ----------
    machine : Machine
    settings : PlanSettings
    axes : tuple of str
        Axes to identify, in execution order.

    Returns
    -------
    IdentPlan

    Raises
    ------
    InputError
        If an axis' travel is too short for the ladder's highest speed.
    """
    s = settings
    if s.n_speeds < 5:
        raise InputError(f"n_speeds must be at least 5 (eq. 7 has 4 parameters per direction), "
                         f"got {s.n_speeds}")
    acc = np.array([min(a.limits.acceleration_mm_s2, machine.motion.acceleration_max_mm_s2)
                    for a in machine.axes])
    jerk = np.array([min(a.limits.jerk_mm_s3, machine.motion.jerk_max_mm_s3)
                     for a in machine.axes])
    lo = np.array([a.limits.travel_min_mm for a in machine.axes])
    hi = np.array([a.limits.travel_max_mm for a in machine.axes])
    margin = s.margin_fraction * (hi - lo)
    start = np.array([_round_pos(v) for v in lo + margin])
    passes: list[Pass] = []
    speeds: dict[str, np.ndarray] = {}
    for name in axes:
        j = AXIS_NAMES.index(name)
        ax = machine.axes[j]
        rg = ax.servo.rg_mm_per_rad
        usable = (hi[j] - margin[j]) - start[j]
        v_top = s.speed_fraction * axis_speed_limit_mm_s(machine, j, s.speed_cap_mm_s)
        w_lo = s.omega_min_factor * ax.friction.omega_zero_rad_s
        w_hi = v_top / rg
        if w_hi <= 2 * w_lo:
            raise InputError(f"axis {name}: speed limit {v_top:g} mm/s is too close to the zero "
                             f"band Ω_ω = {ax.friction.omega_zero_rad_s:g} rad/s for a ladder")
        # geometric: dense where eq. (7) bends; plus evenly spaced fast speeds, where the
        # Stribeck terms have died out and the viscous slope (B) shows
        ladder = np.union1d(np.geomspace(w_lo, w_hi, s.n_speeds),
                            np.linspace(w_hi / 2, w_hi, s.n_fast + 1)[:-1])
        speeds[name] = ladder
        ramp_s = lambda v: v / acc[j] + acc[j] / jerk[j]   # noqa: E731  (profile duration - L/v)
        for w in ladder:
            v = _round_feed(w * rg)
            cruise_s = s.settle_s + s.measure_s
            length = v * (cruise_s + ramp_s(v))
            if length > usable:
                raise InputError(
                    f"axis {name}: travel {lo[j]:g}..{hi[j]:g} mm is too short for "
                    f"{s.settle_s + s.measure_s:g} s of cruise at {v:g} mm/s (needs "
                    f"{length:.1f} mm); lower speed_fraction or settle/measure times")
            if w >= w_hi / 2:
                # fast speeds average longer (as far as the travel allows): B needs them
                length = min(v * (max(cruise_s, s.fast_cruise_s) + ramp_s(v)), usable)
            end = _round_pos(start[j] + length)
            for _ in range(s.fast_repeats if w >= w_hi / 2 else 1):
                passes.append(Pass(j, CRUISE, start[j], end, v, s.dwell_s))
                passes.append(Pass(j, CRUISE, end, start[j], v, s.dwell_s))
        v = _round_feed(v_top)
        length = min(v * (s.accel_cruise_s + ramp_s(v)), usable)
        end = _round_pos(start[j] + length)
        for _ in range(s.n_accel):
            passes.append(Pass(j, ACCEL, start[j], end, v, s.dwell_s))
            passes.append(Pass(j, ACCEL, end, start[j], v, s.dwell_s))
        # pre-sliding: +a, -a, +a, -a, back, each held (the drive sticks throughout)
        f = _round_feed(s.reversal_feed_mm_s)
        for a_um in s.reversal_um:
            a = a_um * 1e-3
            levels = [_round_pos(start[j] + c * a) for c in (1.0, -1.0, 1.0, -1.0)] + [start[j]]
            prev = start[j]
            for lv in levels:
                passes.append(Pass(j, REVERSAL, prev, lv, f, s.reversal_dwell_s))
                prev = lv
    return IdentPlan(machine=machine.name, sample_period_s=machine.sample_period_s,
                     start_mm=start, passes=tuple(passes), speeds_rad_s=speeds,
                     acceleration_mm_s2=acc, jerk_mm_s3=jerk)


def top_feed_mm_s(plan: IdentPlan) -> float:
    """Highest programmed feed of the plan (mm/s)."""
    return max((p.feed_mm_s for p in plan.passes), default=0.0)


def fastest_pass_mm_s(machine: Machine, settings: PlanSettings = PlanSettings()) -> float:
    """The feed of the fastest pass :func:`make_plan` gives any axis of ``machine`` (mm/s),
    without building the plan (which needs enough travel)."""
    return max(_round_feed(settings.speed_fraction
                           * axis_speed_limit_mm_s(machine, j, settings.speed_cap_mm_s))
               for j in range(len(machine.axes)))


def machine_for_plan(machine: Machine, plan: IdentPlan) -> Machine:
    """``machine`` with ``motion.feed_max_mm_s`` raised to the plan's top feed, if below.

    What the identification run is planned with (the axis limits, accelerations and
    jerks stay as they are): the planner clamps every G1 to ``feed_max_mm_s``.
    """
    top = top_feed_mm_s(plan)
    if top <= machine.motion.feed_max_mm_s:
        return machine
    data = copy.deepcopy(machine.raw)
    # round up so the rounded G-code feeds stay inside the limit
    data["motion"]["feed_max_mm_s"] = math.ceil(top * 1e3) / 1e3
    return parse_machine(data, f"{machine.source} (feed_max raised for identification)")


# --------------------------------------------------------------------------- G-code
#: What a log of the run holds, column by column (name, unit, meaning): the one list the
#: program's header, the HAL file and the log reader's documentation follow.
LOG_SIGNALS = (("cmd_mm", "mm", "commanded position R(k), what the interpolator sends"),
               ("meas_mm", "mm", "measured position P(k), encoder or scale"),
               ("u_V", "V", "control signal u(k) of the velocity loop to the amplifier"))


def planned_duration_s(gcode: str, machine: Machine) -> float:
    """How long the program ``gcode`` runs as postproc plans it (s).

    The program read by the G-code front end and planned (``interp.planner``, without
    sampling) under ``machine``: exact stops, jerk-limited ramps and dwells included, the
    figure ``postproc trajectory`` gives for it. Plan with :func:`machine_for_plan` to
    get the duration of a run with the raised feed limit.
    """
    from postproc.interp.frontend import parse_program      # lazy: front end and planner
    from postproc.interp.planner import build_plan
    return build_plan(parse_program(gcode, machine, "identification program"),
                      machine).total_time_s


def write_gcode(plan: IdentPlan, *, duration_s: float | None = None,
                hal_file: str = "ident.hal", log_file: str = "ident.log",
                machine_file: str = "<machine file>") -> str:
    """The plan as a G-code program (G21 G90 G94, single-axis G1, G4 dwells).

    The header says how to run it (the feed limit the controller needs, how long it
    takes), what to log (the columns of :data:`LOG_SIGNALS`, with units, every control
    period) and how (``hal_file`` with ``halsampler``), and the command that fits the log.

    Parameters
    ----------
    plan : IdentPlan
    duration_s : float, optional
        The run's duration for the header (:func:`planned_duration_s`).
    hal_file, log_file, machine_file : str
        Names the header's commands use.

    Returns
    -------
    str
        Program text; feeds in mm/min, dwells in seconds (``G4 P``).
    """
    top = top_feed_mm_s(plan)
    columns = ", ".join(f"{a.lower()}_{sig} {unit}" for a in AXIS_NAMES
                        for sig, unit, _ in LOG_SIGNALS)
    lines = [
        f"(postproc identify --plan: identification program for machine '{plan.machine}')",
        "(one axis at a time: constant-velocity passes at a ladder of speeds in both)",
        "(directions, then acceleration passes, then steps of a few tenths of a micron)",
        "(at rest, pre-sliding. Clear the whole travel before running.)",
        "(RUN: feeds up to "
        f"{top * 60:.{FEED_DECIMALS}f} mm/min: raise the feed limit to {top:.3f} mm/s for "
        "this run)",
        "(  in the controller, e.g. LinuxCNC TRAJ MAX_LINEAR_VELOCITY and each AXIS and)",
        f"(  JOINT MAX_VELOCITY at least {top:.3f} mm/s, feed override at 100 percent.)",
    ]
    if duration_s is not None:
        lines.append(f"(  it takes about {duration_s / 60:.1f} min, {duration_s:.0f} s, as "
                     "postproc plans it with that feed limit.)")
    lines += [
        f"(LOG every control period, {plan.sample_period_s:g} s, without gaps, the columns)",
        f"(  t_s s, {columns})",
        "(  cmd = commanded position, meas = measured position, u = control signal to the)",
        "(  amplifier in V. On LinuxCNC load the HAL file and capture while this runs:)",
        f"(  halcmd -f {hal_file}, then halsampler -t > {log_file}; check its signal names)",
        "(  first, see its header. Any other logger: a CSV with a header row t_s,x_cmd_mm,...)",
        f"(FIT: postproc identify {log_file} --machine {machine_file})",
        "(  with the machine file of your part programs, not one with the raised limit.)",
        "G21 G90 G94 G17",
        "G61",
    ]
    # approach the start one axis at a time, Z first (away from the table on a mill)
    approach_feed = min(p.feed_mm_s for p in plan.passes) if plan.passes else 1.0
    approach_feed = max(approach_feed, 5.0)
    for j in (2, 0, 1):
        lines.append(f"G1 {AXIS_NAMES[j]}{plan.start_mm[j]:.{POS_DECIMALS}f} "
                     f"F{approach_feed * 60:.{FEED_DECIMALS}f}")
    lines.append(f"G4 P{1.0:.3f}")
    current = None
    for p in plan.passes:
        name = AXIS_NAMES[p.axis]
        if p.axis != current:
            lines.append(f"(axis {name})")
            current = p.axis
        lines.append(f"G1 {name}{p.end_mm:.{POS_DECIMALS}f} F{p.feed_mm_s * 60:.{FEED_DECIMALS}f}")
        lines.append(f"G4 P{p.dwell_s:.3f}")
    lines.append("M2")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- reference
def _move_velocity(length_mm: float, v_mm_s: float, a_mm_s2: float, j_mm_s3: float,
                   Ts_s: float) -> np.ndarray:
    """Speed samples of a rest-to-rest jerk-limited move of ``length_mm`` (> 0).

    A rectangular speed pulse of height ~v and duration L/v, convolved with two unit-area
    boxes of v/a and a/j samples (rounded up): the distance is kept exactly, the peak
    acceleration is v / max(v/a, a/j) <= a and the jerk v / ((v/a)(a/j)) <= j.
    """
    n_j = max(1, int(math.ceil(a_mm_s2 / (j_mm_s3 * Ts_s) - 1e-9)))
    while True:
        n_c = max(1, int(round(length_mm / (v_mm_s * Ts_s))))
        height = length_mm / (n_c * Ts_s)        # the speed actually cruised at
        n_a = max(1, int(math.ceil(height / (a_mm_s2 * Ts_s) - 1e-9)))
        # a pulse shorter than both ramps would overlap the jerk phases (jerk up to 2j):
        # such a short move cannot reach v, so it is planned slower
        if n_c >= n_a + n_j or n_c == 1:
            break
        v_mm_s *= 0.98
    pulse = np.full(n_c, height)
    return _box(_box(pulse, n_a), n_j)


def _box(x: np.ndarray, n: int) -> np.ndarray:
    """Full convolution of ``x`` with a unit-area box of ``n`` samples, O(len(x))."""
    c = np.concatenate([np.zeros(n), np.cumsum(np.concatenate([x, np.zeros(n - 1)]))])
    return (c[n:] - c[:-n]) / n


def plan_reference(plan: IdentPlan, *, lead_in_s: float = 0.5) -> Reference:
    """The plan as a 1 ms axis reference R(k), starting at rest on ``plan.start_mm``.

    Parameters
    ----------
    plan : IdentPlan
    lead_in_s : float
        Rest at the start before the first pass.

    Returns
    -------
    Reference
        ``line`` holds the index of the pass + 1 in force (0 during the lead-in).
    """
    Ts = plan.sample_period_s
    pieces_v: list[np.ndarray] = []
    pieces_axis: list[np.ndarray] = []
    pieces_line: list[np.ndarray] = []
    n0 = int(round(lead_in_s / Ts))
    pieces_v.append(np.zeros(n0))
    pieces_axis.append(np.zeros(n0, dtype=np.int64))
    pieces_line.append(np.zeros(n0, dtype=np.int64))
    for i, p in enumerate(plan.passes):
        length = p.end_mm - p.start_mm
        vel = _move_velocity(abs(length), p.feed_mm_s, plan.acceleration_mm_s2[p.axis],
                             plan.jerk_mm_s3[p.axis], Ts) * math.copysign(1.0, length)
        nd = int(round(p.dwell_s / Ts))
        v = np.concatenate([vel, np.zeros(nd)])
        pieces_v.append(v)
        pieces_axis.append(np.full(len(v), p.axis, dtype=np.int64))
        pieces_line.append(np.full(len(v), i + 1, dtype=np.int64))
    vel_all = np.concatenate(pieces_v)
    axis_all = np.concatenate(pieces_axis)
    n = len(vel_all) + 1
    pos = np.empty((n, 3))
    for j in range(3):
        vj = np.where(axis_all == j, vel_all, 0.0)
        pos[0, j] = plan.start_mm[j]
        pos[1:, j] = plan.start_mm[j] + np.cumsum(vj) * Ts
    line = np.concatenate([np.concatenate(pieces_line), [len(plan.passes)]])
    return Reference(t_s=np.arange(n) * Ts, position_mm=pos, line=line, sample_period_s=Ts,
                     source=f"identify plan of {plan.machine}")


# --------------------------------------------------------------------------- HAL
#: The HAL signals :func:`write_hal` nets by default, as pncconf names those of a servo
#: configuration; ``{axis}`` is x, y or z and ``{joint}`` 0, 1 or 2.
HAL_SIGNALS = {"cmd_mm": "{axis}-pos-cmd", "meas_mm": "{axis}-pos-fb", "u_V": "{axis}-output"}


def hal_signal_names(patterns: dict[str, str] | None = None) -> list[str]:
    """The 9 HAL signal names in log order (x_cmd_mm x_meas_mm x_u_V y_cmd_mm ...).

    Parameters
    ----------
    patterns : dict, optional
        Per log signal (``cmd_mm``, ``meas_mm``, ``u_V``) a pattern with ``{axis}`` and/or
        ``{joint}``; missing ones default to :data:`HAL_SIGNALS`.

    Raises
    ------
    InputError
        A pattern with another placeholder, or names that are not distinct HAL names.
    """
    pats = dict(HAL_SIGNALS, **(patterns or {}))
    names = []
    for j, a in enumerate(AXIS_NAMES):
        for sig, _, _ in LOG_SIGNALS:
            try:
                name = pats[sig].format(axis=a.lower(), joint=j)
            except (KeyError, IndexError, ValueError) as exc:
                raise InputError(f"HAL signal pattern for {sig} {pats[sig]!r}: only {{axis}} and "
                                 f"{{joint}} may be used ({exc})") from None
            if not name or any(c.isspace() for c in name) or "=" in name:
                raise InputError(f"HAL signal pattern for {sig} {pats[sig]!r} gives {name!r}: "
                                 "not a HAL signal name")
            names.append(name)
    if len(set(names)) != len(names):
        raise InputError("the HAL signal patterns give the same name twice "
                         f"({' '.join(names)}); use {{axis}} or {{joint}} in each")
    return names


def write_hal(plan: IdentPlan, depth: int = 16384, signals: dict[str, str] | None = None,
              *, hal_file: str = "ident.hal", log_file: str = "ident.log") -> str:
    """A HAL file that feeds the log channels to ``sampler`` for ``halsampler``.

    Channel order (9 floats): x_cmd_mm x_meas_mm x_u_V y_cmd_mm ... z_u_V. The signals
    netted are :func:`hal_signal_names` of ``signals`` (pncconf's names by default); the
    file's header says how to check them and what they must carry.
    """
    names = hal_signal_names(signals)
    lines = [f"# postproc identify: log the identification run of '{plan.machine}'",
             "# channels: " + " ".join(f"{a.lower()}_{sig}" for a in AXIS_NAMES
                                        for sig, _, _ in LOG_SIGNALS),
             "# Each channel is an existing signal of your configuration:",
             *(f"#   {a.lower()}_{sig} [{unit}] {what}" for a in AXIS_NAMES[:1]
               for sig, unit, what in LOG_SIGNALS),
             "#   (the same for y and z). The names below are pncconf's for a servo",
             "#   configuration; list yours with 'halcmd show sig' while LinuxCNC runs, and",
             "#   write this file again with 'postproc identify --plan --hal-cmd PATTERN",
             "#   --hal-fb PATTERN --hal-u PATTERN' ({axis} = x, y, z; {joint} = 0, 1, 2).",
             "#   A name that does not exist is created unconnected and logs zeros (the fit",
             "#   then refuses the log: 'never moved'). u must be in V: if your signal is in",
             "#   other units (a PWM duty, a DAC count), scale it before logging.",
             f"# Capture: halcmd -f {hal_file}; halsampler -t > {log_file} (period "
             f"{plan.sample_period_s:g} s, the servo thread's)",
             f"loadrt sampler depth={depth} cfg={'f' * 9}",
             "addf sampler.0 servo-thread"]
    for pin, name in enumerate(names):
        lines.append(f"net {name} => sampler.0.pin.{pin}")
    return "\n".join(lines) + "\n"

"""Machine files: the YAML description of a machine, validated into frozen dataclasses.

A machine file holds, per feed axis, the servo model, the P-PI controller and
the Stribeck friction of the paper's Table 1, the motion limits the planner
uses, the NMPFP settings, the set-up the G-code interpreter needs (G28/G30
positions, work offsets, tool table), the G-code dialect of its programs, the
controller the tables are written for and, optionally, the virtual CNC's plant
(``plant:``, schema in :mod:`postproc.config.plant`). Everything is checked here,
once, at load: later stages trust these
objects. Every error names the file, the dotted key path (which includes the
axis) and the value.

Units (also in every key name): mm, s, rad, V, A, N·m, kg·m².
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from postproc.config.plant import NOMINAL, Plant, parse_plant
from postproc.config.reader import AXIS_NAMES, Section, check, numbers_in, read_yaml
from postproc.config.stability import check_machine_loops, check_plant_loops
from postproc.errors import MachineFileError

STICK_MODELS = ("karnopp", "paper")
#: G-code dialects the front end reads (``gcode.dialect``); LinuxCNC's is the reference.
GCODE_DIALECTS = ("linuxcnc", "fanuc", "grbl")

# Physical ranges of the numbers (inclusive; each schema function below states the rest).
# They span the machine tools the model describes, from a slow grinder to a linear-motor
# high-speed mill, and keep every derived size finite: the planner's sample count grows as
# 1/velocity, 1/acceleration and 1/jerk^(1/3), the model's matrices with 1/sample period.
SAMPLE_PERIOD_S = (1e-4, 1e-2)      # 10 kHz .. 100 Hz position loop
VELOCITY_MM_S = (0.1, 2000.0)       # 6 mm/min .. 120 m/min
ACCELERATION_MM_S2 = (1.0, 1e5)     # 1 mm/s² .. 10 g
JERK_MM_S3 = (10.0, 1e7)            # 10 mm/s³ .. 10^4 m/s³
TRAVEL_MM = 1e4                     # |coordinate| of travel, G28/G30 and work offsets: 10 m
TOOL_LENGTH_MM = 1e3                # |tool length offset|
FRICTION_MAX_V = 10.0               # |friction level|: a ±10 V command interface
PRESLIDING_UM = (0.0, 50.0)         # table travel at the static level (0: the rigid stick)
#: The quasi-static pre-sliding spring closes a loop with the position controller in the stick
#: band (postproc.drive.friction.creep): its gain K_p(K_v + K_i)/k must stay below this.
PRESLIDING_LOOP_GAIN_MAX = 0.5


# --------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class ServoParams:
    """Rigid-body feed drive of eq. (1)."""

    Ka_A_per_V: float          # current amplifier gain
    Kt_Nm_per_A: float         # motor torque constant
    rg_mm_per_rad: float       # lead-screw gain (pitch / 2π)
    J_kg_m2: float             # equivalent inertia
    B_kg_m2_per_s: float       # viscous damping (viscous friction folded in, see eq. 7)


@dataclass(frozen=True)
class ControllerParams:
    """P-PI position/velocity cascade with velocity feedforward, eqs. (3)-(5)."""

    Kf: float                  # velocity feedforward coefficient (1 = full)
    Kp_rad_per_mm_s: float     # position loop gain: rad/s of velocity command per mm of error
    Kv_V_s_per_rad: float      # velocity loop gain
    Tv_s: float                # velocity loop integral time


@dataclass(frozen=True)
class StribeckParams:
    """Stribeck friction of eq. (7), expressed as an equivalent control voltage.

    The negative-direction parameters are negative numbers, as in Table 1.
    """

    ds_pos_V: float
    ds_neg_V: float
    dc_pos_V: float
    dc_neg_V: float
    omega_zero_rad_s: float    # Ω_ω, threshold of zero angular velocity
    omega1_pos_rad_s: float
    omega1_neg_rad_s: float
    omega2_pos_rad_s: float
    omega2_neg_rad_s: float
    # How the stick branch of eq. (7) is read in discrete time (see postproc.drive.friction):
    # "karnopp": a sticking drive stops (friction also absorbs the step's momentum);
    # "paper": friction equals the applied signal only, so the drive may coast in the band.
    stick: str = "karnopp"
    # Pre-sliding of the stick band (postproc.drive.friction.creep): the table's elastic
    # travel, µm, at the mean static level; 0 (the default, key absent) is the rigid stick.
    presliding_um: float = 0.0

    def scaled(self, factor: float, static_only: bool = False) -> "StribeckParams":
        """The same curve with every friction level (or only d_s±) multiplied by ``factor``.

        The pre-sliding travel at the static level is kept (the spring scales with it).
        """
        fc = 1.0 if static_only else factor
        return StribeckParams(
            self.ds_pos_V * factor, self.ds_neg_V * factor,
            self.dc_pos_V * fc, self.dc_neg_V * fc,
            self.omega_zero_rad_s, self.omega1_pos_rad_s, self.omega1_neg_rad_s,
            self.omega2_pos_rad_s, self.omega2_neg_rad_s, self.stick, self.presliding_um)

    @property
    def presliding_V_per_mm(self) -> float:
        """k, the pre-sliding stiffness: mean static level / travel at it, V per mm of table
        travel; 0 for the rigid stick."""
        if self.presliding_um <= 0.0:
            return 0.0
        return 0.5 * (abs(self.ds_pos_V) + abs(self.ds_neg_V)) / (self.presliding_um * 1e-3)


@dataclass(frozen=True)
class AxisLimits:
    """Motion limits of one axis for the planner."""

    velocity_mm_s: float
    acceleration_mm_s2: float
    jerk_mm_s3: float
    travel_min_mm: float
    travel_max_mm: float


@dataclass(frozen=True)
class AxisConfig:
    """Everything known about one feed axis."""

    name: str
    servo: ServoParams
    controller: ControllerParams
    friction: StribeckParams
    limits: AxisLimits


@dataclass(frozen=True)
class MotionConfig:
    """Path-level limits of the planner (the paper plans at 20 mm/s, 200 mm/s², 2000 mm/s³)."""

    feed_max_mm_s: float
    acceleration_max_mm_s2: float
    jerk_max_mm_s3: float
    rapid_mm_s: float
    blend_tolerance_mm: float  # corner tolerance under G64 without P
    settle_s: float = 0.5      # end point held after the program's last move


@dataclass(frozen=True)
class NmpfpConfig:
    """Settings of the receding-horizon optimiser, eqs. (11)-(18)."""

    n_p: int                   # prediction horizon, samples
    n_c: int                   # control horizon, samples
    n_apply: int               # samples applied per window before re-solving
    du_max_V: float            # Δū, bound on |u_c(k+1) - u_c(k)|
    # Sequential convex programming (postproc.nmpfp.scp); scaled units: z = Δu_c/Δū, errors µm.
    max_iterations: int = 4    # SCP subproblems per window
    tolerance_um2: float = 1e-2  # stop when the predicted decrease of J (µm²) is below this
    tolerance_rel: float = 0.0   # ... or below this fraction of J
    trust_radius: float = 1.0  # initial trust-region half-width on z (the box is [-1, 1])
    polish_iterations: int = 0  # L-BFGS-B iterations on the true cost after the SCP (0: none)
    prox_weight: float = 1e-4  # λ, proximal weight on the step (µm² per unit z²)
    rest_samples: int = 300    # a still reference this long splits the trajectory into chunks
    # Friction scales whose models the cost averages (postproc.nmpfp.predict); (1.0,) is eq. (14).
    friction_scales: tuple[float, ...] = (1.0,)
    # Which levels of eq. (7) the scales multiply: "all" (d_s± and d_c±) or "static" (d_s±
    # only: a break-away margin, so the optimum does not balance u_a on the static level).
    friction_scales_levels: str = "all"
    input_weight: float = 0.0  # µm² per V², weight of ‖U‖² in the cost; 0 is eq. (14)
    # µm² per V², weight of u_c² where the axis' reference stands still (postproc.nmpfp.predict);
    # the model is indifferent there (eq. 7 sticks), a real drive creeps: on by default
    rest_weight: float = 1.0
    # Start states after a long rest whose errors the cost averages (postproc.nmpfp.compensate
    # .start_scenarios): "model" (the model's own rest state, eq. 7's rigid stick) or h, the
    # drive settled on R with its integrator holding h × the Coulomb level of its last motion.
    start_scenarios: tuple[str | float, ...] = ("model",)
    # What h multiplies: "coulomb" (d_c± in the last motion's direction) or "stop" (the
    # friction the model held when it stuck at the last stop, u_c included).
    start_held: str = "coulomb"
    # Pre-sliding travels (µm at the static level, postproc.drive.friction.creep) whose models
    # the cost averages, each friction scale with each (postproc.nmpfp.predict.cost_models):
    # a design robust to a stick band from rigid (0) to soft without identifying it. Empty:
    # the machine file's own axes.<a>.friction.presliding_um.
    presliding_scenarios_um: tuple[float, ...] = ()
    # Where the pre-sliding models serve: "cost" (the windows predict with them) or "rest"
    # (the windows plan with the rigid stick; pre-sliding sets only the model's state where
    # a chunk starts after a long rest, and the predicted errors).
    presliding_in: str = "cost"


@dataclass(frozen=True)
class SetupConfig:
    """What the G-code interpreter needs from the machine: G28/G30 positions, offsets, tools."""

    g28_mm: tuple[float, float, float]
    g30_mm: tuple[float, float, float]
    work_offsets_mm: dict[str, tuple[float, float, float]]   # "G54" .. "G59.3"
    tool_lengths_mm: dict[int, float]                        # tool number -> length offset


@dataclass(frozen=True)
class ControllerOutput:
    """The controller the compensation tables are written for."""

    writers: tuple[str, ...]
    options: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class GCodeConfig:
    """How the front end reads the programs written for this machine."""

    dialect: str = "linuxcnc"  # one of GCODE_DIALECTS: whose G-code the CAM post writes


@dataclass(frozen=True)
class Machine:
    """A validated machine file."""

    name: str
    source: str
    sample_period_s: float
    axes: tuple[AxisConfig, ...]      # in AXIS_NAMES order
    motion: MotionConfig
    nmpfp: NmpfpConfig
    setup: SetupConfig
    controller: ControllerOutput
    gcode: GCodeConfig = GCodeConfig()
    # The virtual CNC's plant (``plant:`` of the machine file), validated with the rest;
    # the nominal model when the file has none.
    plant: Plant = NOMINAL
    raw: dict = field(repr=False, compare=False, default_factory=dict)

    def axis(self, name: str) -> AxisConfig:
        """The axis called ``name`` ("X", "Y" or "Z")."""
        for a in self.axes:
            if a.name == name:
                return a
        raise KeyError(name)


# --------------------------------------------------------------------------- sections
def _servo(s: Section) -> ServoParams:
    p = ServoParams(
        Ka_A_per_V=s.number("Ka_A_per_V", within=(1e-3, 1e3)),
        Kt_Nm_per_A=s.number("Kt_Nm_per_A", within=(1e-3, 1e2)),
        rg_mm_per_rad=s.number("rg_mm_per_rad", within=(1e-2, 1e2)),
        J_kg_m2=s.number("J_kg_m2", above=0, within=(1e-7, 10.0)),
        B_kg_m2_per_s=s.number("B_kg_m2_per_s", at_least=0, within=(0.0, 10.0)),
    )
    s.finish()
    return p


def _controller(s: Section) -> ControllerParams:
    p = ControllerParams(
        Kf=s.number("Kf", within=(0.0, 1.5)),
        Kp_rad_per_mm_s=s.number("Kp_rad_per_mm_s", within=(1e-2, 1e4)),
        Kv_V_s_per_rad=s.number("Kv_V_s_per_rad", within=(1e-4, 1e2)),
        Tv_s=s.number("Tv_s", within=(1e-4, 100.0)),
    )
    s.finish()
    return p


def _friction(s: Section) -> StribeckParams:
    p = StribeckParams(
        ds_pos_V=s.number("ds_pos_V", within=(0.0, FRICTION_MAX_V)),
        ds_neg_V=s.number("ds_neg_V", within=(-FRICTION_MAX_V, 0.0)),
        dc_pos_V=s.number("dc_pos_V", within=(0.0, FRICTION_MAX_V)),
        dc_neg_V=s.number("dc_neg_V", within=(-FRICTION_MAX_V, 0.0)),
        omega_zero_rad_s=s.number("omega_zero_rad_s", above=0, within=(0.0, 10.0)),
        omega1_pos_rad_s=s.number("omega1_pos_rad_s", within=(1e-3, 1e4)),
        omega1_neg_rad_s=s.number("omega1_neg_rad_s", below=0, within=(-1e4, -1e-3)),
        omega2_pos_rad_s=s.number("omega2_pos_rad_s", within=(1e-3, 1e4)),
        omega2_neg_rad_s=s.number("omega2_neg_rad_s", below=0, within=(-1e4, -1e-3)),
        stick=s.string("stick", "karnopp"),
        presliding_um=s.number("presliding_um", 0.0, within=PRESLIDING_UM),
    )
    check(p.stick in STICK_MODELS, f"must be one of {', '.join(STICK_MODELS)}", s.file,
           s.key("stick"), p.stick)
    # Static friction is the break-away level: it cannot be below the sliding (Coulomb) level.
    check(p.ds_pos_V >= p.dc_pos_V, f"must be >= dc_pos_V = {p.dc_pos_V:g} V (static friction "
           "below Coulomb friction is not physical)", s.file, s.key("ds_pos_V"), p.ds_pos_V)
    check(p.ds_neg_V <= p.dc_neg_V, f"must be <= dc_neg_V = {p.dc_neg_V:g} V (static friction "
           "below Coulomb friction is not physical)", s.file, s.key("ds_neg_V"), p.ds_neg_V)
    s.finish()
    return p


def _limits(s: Section) -> AxisLimits:
    travel = s.raw("travel_mm")
    if not numbers_in(travel, 2, -TRAVEL_MM, TRAVEL_MM) or not travel[0] < travel[1]:
        raise MachineFileError(f"must be [min, max] in mm with min < max, each in "
                               f"[{-TRAVEL_MM:g}, {TRAVEL_MM:g}]", s.file,
                               s.key("travel_mm"), travel)
    p = AxisLimits(
        velocity_mm_s=s.number("velocity_mm_s", within=VELOCITY_MM_S),
        acceleration_mm_s2=s.number("acceleration_mm_s2", within=ACCELERATION_MM_S2),
        jerk_mm_s3=s.number("jerk_mm_s3", within=JERK_MM_S3),
        travel_min_mm=float(travel[0]),
        travel_max_mm=float(travel[1]),
    )
    s.finish()
    return p


def _axis(name: str, s: Section, Ts_s: float) -> AxisConfig:
    a = AxisConfig(name=name, servo=_servo(s.section("servo")),
                   controller=_controller(s.section("controller")),
                   friction=_friction(s.section("friction")),
                   limits=_limits(s.section("limits")))
    _check_presliding(a, a.friction.presliding_um, Ts_s, s.file,
                      s.key("friction") + ".presliding_um")
    s.finish()
    return a


def presliding_max_um(axis: AxisConfig, Ts_s: float) -> float:
    """The softest pre-sliding travel (µm) the axis' position loop allows.

    In the stick band the quasi-static spring (postproc.drive.friction.creep) and the
    position loop form a sampled loop of gain K_p (K_v + K_i) / k, k the stiffness (V/mm);
    it must stay at most :data:`PRESLIDING_LOOP_GAIN_MAX`.
    """
    c, f = axis.controller, axis.friction
    gain = c.Kp_rad_per_mm_s * c.Kv_V_s_per_rad * (1.0 + Ts_s / c.Tv_s)      # V/mm
    return PRESLIDING_LOOP_GAIN_MAX * 0.5 * (abs(f.ds_pos_V) + abs(f.ds_neg_V)) / gain * 1e3


def _check_presliding(axis: AxisConfig, travel_um: float, Ts_s: float, file: str,
                      key: str) -> None:
    top = presliding_max_um(axis, Ts_s)
    check(travel_um <= top, f"must be at most {top:.3g} µm on axis {axis.name} (a softer "
          "stick band and this axis' position loop form an unstable sampled loop)",
          file, key, travel_um)


def _motion(s: Section) -> MotionConfig:
    m = MotionConfig(
        feed_max_mm_s=s.number("feed_max_mm_s", within=VELOCITY_MM_S),
        acceleration_max_mm_s2=s.number("acceleration_max_mm_s2", within=ACCELERATION_MM_S2),
        jerk_max_mm_s3=s.number("jerk_max_mm_s3", within=JERK_MM_S3),
        rapid_mm_s=s.number("rapid_mm_s", within=VELOCITY_MM_S),
        blend_tolerance_mm=s.number("blend_tolerance_mm", within=(0.0, 10.0)),
        settle_s=s.number("settle_s", 0.5, within=(0.0, 60.0)),
    )
    s.finish()
    return m


def _friction_scales(s: Section, key: str) -> tuple[float, ...]:
    """``nmpfp.friction_scales``: 1 to 5 distinct factors in [0.5, 2], one of them near 1."""
    v = s.raw(key, [1.0])
    if not (isinstance(v, (list, tuple)) and 1 <= len(v) <= 5
            and numbers_in(v, len(v), -math.inf, math.inf)):
        raise MachineFileError("must be a list of 1 to 5 numbers (friction levels × factor)",
                               s.file, s.key(key), v)
    out = tuple(float(c) for c in v)
    check(all(0.5 <= c <= 2.0 for c in out), "every factor must be in [0.5, 2]", s.file,
           s.key(key), v)
    check(len(set(out)) == len(out), "factors must be distinct", s.file, s.key(key), v)
    check(min(abs(c - 1.0) for c in out) <= 0.05, "one factor must be within 0.05 of 1 "
           "(the machine file's friction)", s.file, s.key(key), v)
    return out


def _start_scenarios(s: Section, key: str) -> tuple[str | float, ...]:
    """``nmpfp.start_scenarios``: 1 to 5 distinct entries, each "model" or a number in [-1, 1]."""
    v = s.raw(key, ["model"])
    ok = isinstance(v, (list, tuple)) and 1 <= len(v) <= 5 and all(
        c == "model" or numbers_in([c], 1, -1.0, 1.0) for c in v)
    if not ok:
        raise MachineFileError("must be a list of 1 to 5 entries, each 'model' (the model's "
                               "rest state) or a number in [-1, 1] (settled, the integrator "
                               "holding that share of the last Coulomb level)",
                               s.file, s.key(key), v)
    out = tuple(c if c == "model" else float(c) for c in v)
    check(len(set(out)) == len(out), "entries must be distinct", s.file, s.key(key), v)
    return out


def _presliding_scenarios(s: Section, key: str) -> tuple[float, ...]:
    """``nmpfp.presliding_scenarios_um``: 0 to 5 distinct travels in µm (0: rigid)."""
    v = s.raw(key, [])
    if not (isinstance(v, (list, tuple)) and len(v) <= 5
            and numbers_in(v, len(v), *PRESLIDING_UM)):
        raise MachineFileError(f"must be a list of 0 to 5 pre-sliding travels in µm, each in "
                               f"[{PRESLIDING_UM[0]:g}, {PRESLIDING_UM[1]:g}] (0: rigid)",
                               s.file, s.key(key), v)
    out = tuple(float(c) for c in v)
    check(len(set(out)) == len(out), "travels must be distinct", s.file, s.key(key), v)
    return out


def _nmpfp(s: Section) -> NmpfpConfig:
    n = NmpfpConfig(
        n_p=s.integer("n_p", at_least=1, at_most=1000),
        n_c=s.integer("n_c", at_least=1, at_most=1000),
        n_apply=s.integer("n_apply", at_least=1, at_most=1000),
        du_max_V=s.number("du_max_V", above=0, within=(0.0, 10.0)),
        max_iterations=s.integer("max_iterations", 4, at_least=1, at_most=100),
        tolerance_um2=s.number("tolerance_um2", 1e-2, above=0, within=(0.0, 1e6)),
        tolerance_rel=s.number("tolerance_rel", 0.0, at_least=0, below=1),
        trust_radius=s.number("trust_radius", 1.0, above=0, at_most=2.0),
        polish_iterations=s.integer("polish_iterations", 0, at_least=0, at_most=10_000),
        prox_weight=s.number("prox_weight", 1e-4, above=0, within=(0.0, 1e6)),
        rest_samples=s.integer("rest_samples", 300, at_least=1, at_most=1_000_000),
        friction_scales=_friction_scales(s, "friction_scales"),
        friction_scales_levels=s.string("friction_scales_levels", "all"),
        input_weight=s.number("input_weight", 0.0, within=(0.0, 1e6)),
        rest_weight=s.number("rest_weight", 1.0, within=(0.0, 1e6)),
        start_scenarios=_start_scenarios(s, "start_scenarios"),
        start_held=s.choice("start_held", ("coulomb", "stop"), "coulomb"),
        presliding_scenarios_um=_presliding_scenarios(s, "presliding_scenarios_um"),
        presliding_in=s.choice("presliding_in", ("cost", "rest"), "cost"),
    )
    check(n.friction_scales_levels in ("all", "static"), "must be 'all' or 'static'", s.file,
           s.key("friction_scales_levels"), n.friction_scales_levels)
    check(n.n_c <= n.n_p, f"must be <= n_p = {n.n_p} (eq. 12 needs n_p >= n_c)", s.file,
           s.key("n_c"), n.n_c)
    check(n.rest_samples >= 2 * n.n_p, f"must be >= 2 n_p = {2 * n.n_p} (a chunk must end "
           "with a settled horizon)", s.file, s.key("rest_samples"), n.rest_samples)
    check(n.n_apply <= n.n_c, f"must be <= n_c = {n.n_c}", s.file, s.key("n_apply"),
           n.n_apply)
    s.finish()
    return n


def _setup(s: Section) -> SetupConfig:
    offsets: dict[str, tuple[float, float, float]] = {}
    wo = s.section("work_offsets_mm", {})
    valid = {f"G{n}" for n in range(54, 60)} | {"G59.1", "G59.2", "G59.3"}
    for key in list(wo.data):
        if key not in valid:
            continue  # finish() reports it with a suggestion
        offsets[key] = wo.vector3(key, limit=TRAVEL_MM)
    wo.finish()
    tools: dict[int, float] = {}
    tl = s.section("tool_lengths_mm", {})
    for key in list(tl.data):
        if isinstance(key, bool) or not isinstance(key, int) or key < 0:
            raise MachineFileError("tool numbers must be whole numbers >= 0", s.file,
                                   tl.key(str(key)), key)
        tools[key] = tl.number(key, within=(-TOOL_LENGTH_MM, TOOL_LENGTH_MM))
    tl.finish()
    st = SetupConfig(g28_mm=s.vector3("g28_mm", [0.0, 0.0, 0.0], limit=TRAVEL_MM),
                     g30_mm=s.vector3("g30_mm", [0.0, 0.0, 0.0], limit=TRAVEL_MM),
                     work_offsets_mm=offsets, tool_lengths_mm=tools)
    s.finish()
    return st


def _controller_output(s: Section) -> ControllerOutput:
    writers = s.raw("writers", ["csv"])
    if (not isinstance(writers, list) or not writers
            or not all(isinstance(w, str) and w for w in writers)):
        raise MachineFileError("must be a non-empty list of writer names", s.file,
                               s.key("writers"), writers)
    options: dict[str, dict[str, Any]] = {}
    for key in list(s.data):
        if key == "writers":
            continue
        value = s.raw(key)
        if not isinstance(value, dict):
            raise MachineFileError("writer options must be a mapping", s.file, s.key(key), value)
        # Writer-specific keys are validated by the writer itself, against its own schema;
        # a file the options name (the LinuxCNC INI) is resolved and checked here, at load.
        options[key] = dict(value)
        if key == "linuxcnc" and "ini" in value:
            options[key]["ini"] = _existing_file(s, f"{key}.ini", value["ini"])
    s.finish()
    return ControllerOutput(writers=tuple(writers), options=options)


def _existing_file(s: Section, key: str, value: Any) -> str:
    """A path in the machine file, absolute against the machine file's folder; must exist."""
    if not isinstance(value, str) or not value.strip():
        raise MachineFileError("must be a file path", s.file, s.key(key), value)
    path = Path(value).expanduser()
    if not path.is_absolute() and s.file and s.file != "<machine>":
        path = Path(s.file).resolve().parent / path
    if not path.is_file():
        raise MachineFileError(f"no such file ({path})", s.file, s.key(key), value)
    return str(path)


def _gcode(s: Section) -> GCodeConfig:
    g = GCodeConfig(dialect=s.choice("dialect", GCODE_DIALECTS, "linuxcnc"))
    s.finish()
    return g


# --------------------------------------------------------------------------- loading
def parse_machine(data: Any, file: str = "<machine>", *, check_loops: bool = True) -> Machine:
    """Validate a machine description already read from YAML.

    Parameters
    ----------
    data : dict
        The parsed YAML document.
    file : str
        Name used in error messages.
    check_loops : bool
        Run the closed-loop stability check (:mod:`postproc.config.stability`, it builds the
        drive model: numba and scipy). Only a command that never steps the drive may skip
        it (``postproc moves`` reads the set-up only).

    Returns
    -------
    Machine

    Raises
    ------
    MachineFileError
        On a missing, unknown, mistyped or non-physical value.
    """
    top = Section(data, "", file)
    name = top.string("name")
    ts = top.number("sample_period_s", within=SAMPLE_PERIOD_S)
    motion = _motion(top.section("motion"))
    axes_s = top.section("axes")
    axes = []
    for axis_name in AXIS_NAMES:
        axes.append(_axis(axis_name, axes_s.section(axis_name), ts))
    axes_s.finish()
    if check_loops:
        check_machine_loops(tuple(axes), ts, file)
    nmpfp = _nmpfp(top.section("nmpfp"))
    for a in axes:
        for t in nmpfp.presliding_scenarios_um:
            _check_presliding(a, t, ts, file, "nmpfp.presliding_scenarios_um")
    setup = _setup(top.section("setup", {}))
    controller = _controller_output(top.section("controller", {}))
    gcode = _gcode(top.section("gcode", {}))
    plant = parse_plant(top.raw("plant"), file) if top.has("plant") else NOMINAL
    if check_loops:
        check_plant_loops(plant, tuple(axes), ts, file)
    top.finish()
    return Machine(name=name, source=file, sample_period_s=ts, axes=tuple(axes), motion=motion,
                   nmpfp=nmpfp, setup=setup, controller=controller, gcode=gcode, plant=plant,
                   raw=data)


def load_machine(path: str | Path, *, check_loops: bool = True) -> Machine:
    """Read and validate a machine file.

    Parameters
    ----------
    path : str or Path
        The YAML file.
    check_loops : bool
        See :func:`parse_machine`.

    Returns
    -------
    Machine

    Raises
    ------
    MachineFileError
        If the file is missing, is not YAML, or fails validation.
    """
    path = Path(path)
    return parse_machine(read_yaml(path, "machine file"), str(path), check_loops=check_loops)


def scaled_machine(machine: Machine, factors: dict[str, float], name: str) -> Machine:
    """The machine file with J, B and friction values multiplied by ``factors``, validated.

    Keys of ``factors``: ``J_kg_m2``, ``B_kg_m2_per_s`` and the prefixes ``ds``, ``dc``,
    ``omega1``, ``omega2`` of eq. (7)'s parameters (both signs). Used to build "true"
    machines that differ from a given file, for identification round trips.
    """
    data = copy.deepcopy(machine.raw)
    for a in AXIS_NAMES:
        ax = data["axes"][a]
        for k in ("J_kg_m2", "B_kg_m2_per_s"):
            ax["servo"][k] *= factors.get(k, 1.0)
        for k in list(ax["friction"]):
            prefix = k.split("_")[0]
            if prefix in ("ds", "dc", "omega1", "omega2"):
                ax["friction"][k] *= factors.get(prefix, 1.0)
    return parse_machine(data, name)


def replace_axis(machine: Machine, axis: AxisConfig) -> Machine:
    """A copy of ``machine`` with one axis replaced (used by robustness sweeps)."""
    axes = tuple(axis if a.name == axis.name else a for a in machine.axes)
    return dataclasses.replace(machine, axes=axes)


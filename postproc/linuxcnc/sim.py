"""A headless LinuxCNC simulator configuration made from a machine file.

Trivial kinematics X Y Z, one joint per axis with the machine file's velocity,
acceleration and travel, ``[TRAJ]`` path limits from ``motion`` (the larger of the rapid and
the feed limit as the maximum velocity), the servo period from ``sample_period_s``, homing
in place (``HOME_SEARCH_VEL = 0``), and a ``pid`` per joint (zero gains, feedback =
command) so that ``pid.N.bias`` exists as on a real servo configuration. The G54 offset and
the tool lengths come from ``setup``.

LinuxCNC 2.9 plans trapezoidal profiles without a jerk limit, so ``jerk_mm_s3`` is not used.
"""

from __future__ import annotations

from postproc.config import AXIS_NAMES, Machine

#: The sampler's columns, in order: what the controller run records every servo period
#: (a pin, ``=signal`` for a pin already netted by the writer's HAL file, or ``=cmd`` for
#: the configuration's signal of the joint's position command, the logger's ``cmd_mm``).
#: The position is the joint's ``motor-pos-cmd``, what the drive's loop is given: it is
#: LinuxCNC's cubic interpolator's output, 2 servo periods behind ``axis.N.pos-cmd``.
RECORD = (("x_mm", "f", "=cmd"), ("y_mm", "f", "=cmd"), ("z_mm", "f", "=cmd"),
          ("bias_x", "f", "=postproc-uc-x"), ("bias_y", "f", "=postproc-uc-y"),
          ("bias_z", "f", "=postproc-uc-z"),
          ("line", "s", "motion.program-line"), ("gate", "b", "=postproc-uc-dout"),
          ("depth", "s", "=postproc-uc-depth"), ("underruns", "s", "=postproc-uc-underruns"))


def ini_text(machine: Machine, driver: str, halfiles: list[str], user_m_path: str,
             time_scale: int = 1) -> str:
    """The INI of the simulator (``[DISPLAY]DISPLAY`` = ``driver``, a program on PATH).

    ``time_scale`` k > 1 runs the same motion k times faster: the servo period divided by
    k, every velocity limit times k and every acceleration limit times k², and the driver
    sets the feed override to k (``MAX_FEED_OVERRIDE = k``). The trajectory planner's
    per-period arithmetic (v += a T, p += v T) is then the same in every period, so each
    servo period records one sample of the unscaled motion. Task-timed dwells are not
    scaled (the settle dwell inside a segment would need the segment end taken from the
    motion's end) and task must still queue moves ahead of a k times faster motion, so
    this is not yet the default (README, LinuxCNC).
    """
    m = machine.motion
    k = int(time_scale)
    period_ns = int(round(machine.sample_period_s * 1e9 / k))
    vmax = max(m.rapid_mm_s, m.feed_max_mm_s) * k
    acc = m.acceleration_max_mm_s2 * k * k
    lines = [
        "# postproc: headless LinuxCNC simulator for machine " + machine.name,
        "[EMC]", "VERSION = 1.1", f"MACHINE = postproc-{machine.name}", "DEBUG = 0",
        "[DISPLAY]", f"DISPLAY = {driver}", "CYCLE_TIME = 0.010",
        f"MAX_FEED_OVERRIDE = {k:d}",
        "[TASK]", "TASK = milltask", "CYCLE_TIME = 0.001",
        "[RS274NGC]", "PARAMETER_FILE = sim.var", f"USER_M_PATH = {user_m_path}",
        "[EMCMOT]", "EMCMOT = motmod", "COMM_TIMEOUT = 1.0", f"SERVO_PERIOD = {period_ns}",
        "[EMCIO]", "EMCIO = io", "CYCLE_TIME = 0.100", "TOOL_TABLE = sim.tbl",
        "[HAL]", *[f"HALFILE = {h}" for h in halfiles],
        "[TRAJ]", "COORDINATES = X Y Z", "LINEAR_UNITS = mm", "ANGULAR_UNITS = degree",
        f"DEFAULT_LINEAR_VELOCITY = {m.feed_max_mm_s * k:g}",
        f"MAX_LINEAR_VELOCITY = {vmax:g}",
        f"DEFAULT_LINEAR_ACCELERATION = {acc:g}", f"MAX_LINEAR_ACCELERATION = {acc:g}",
        "[KINS]", "KINEMATICS = trivkins", f"JOINTS = {len(AXIS_NAMES)}",
    ]
    for j, ax in enumerate(machine.axes):
        lim = ax.limits
        common = [f"MAX_VELOCITY = {lim.velocity_mm_s * k:g}",
                  f"MAX_ACCELERATION = {lim.acceleration_mm_s2 * k * k:g}",
                  f"MIN_LIMIT = {lim.travel_min_mm:g}", f"MAX_LIMIT = {lim.travel_max_mm:g}"]
        home = min(max(0.0, lim.travel_min_mm), lim.travel_max_mm)
        lines += [f"[AXIS_{ax.name}]", *common,
                  f"[JOINT_{j}]", "TYPE = LINEAR", *common, f"HOME = {home:g}",
                  "FERROR = 10", "MIN_FERROR = 10", "HOME_OFFSET = 0", "HOME_SEARCH_VEL = 0",
                  "HOME_LATCH_VEL = 0", "HOME_SEQUENCE = 0"]
    return "\n".join(lines) + "\n"


def sim_hal_text(machine: Machine, num_dio: int) -> str:
    """Motion, the loop-back joints with their ``pid``, E-stop and tool-change loops.

    Signals carry pncconf's names (``x-pos-cmd``, ``x-pos-fb``, ``x-output``), the
    logger's defaults. The feedback is the command copied by a ``lowpass`` of gain 1 after
    ``motion`` (a signal has one writer): the pid sees this period's, motion the last
    period's, as from an encoder read at the start of the period.
    """
    n = len(AXIS_NAMES)
    fb = [f"postproc-sim-fb-{a.lower()}" for a in AXIS_NAMES]
    lines = ["# postproc: simulator HAL (loop-back joints, a pid per joint for pid.N.bias)",
             "loadrt [KINS]KINEMATICS",
             "loadrt [EMCMOT]EMCMOT servo_period_nsec=[EMCMOT]SERVO_PERIOD "
             f"num_joints=[KINS]JOINTS num_dio={num_dio}",
             f"loadrt pid num_chan={n}",
             f"loadrt lowpass names={','.join(fb)}",
             "addf motion-command-handler servo-thread",
             "addf motion-controller servo-thread"]
    for j, a in enumerate(AXIS_NAMES):
        a = a.lower()
        lines += [f"addf {fb[j]} servo-thread", f"setp {fb[j]}.gain 1",
                  f"addf pid.{j}.do-pid-calcs servo-thread",
                  f"setp pid.{j}.Pgain 0", f"setp pid.{j}.Igain 0", f"setp pid.{j}.Dgain 0",
                  f"setp pid.{j}.FF0 0", f"setp pid.{j}.FF1 0",
                  f"net {a}-pos-cmd joint.{j}.motor-pos-cmd => pid.{j}.command {fb[j]}.in",
                  f"net {a}-pos-fb {fb[j]}.out => joint.{j}.motor-pos-fb pid.{j}.feedback",
                  f"net {a}-output pid.{j}.output",
                  f"net {a}-enable joint.{j}.amp-enable-out => pid.{j}.enable"]
    lines += ["net estop-loop iocontrol.0.user-enable-out => iocontrol.0.emc-enable-in",
              "net tool-prep iocontrol.0.tool-prepare => iocontrol.0.tool-prepared",
              "net tool-change iocontrol.0.tool-change => iocontrol.0.tool-changed", ""]
    return "\n".join(lines)


def record_cfg() -> str:
    """The recorder's sampler ``cfg`` string."""
    return "".join(t for _, t, _ in RECORD)


#: The simulator's signals of the joints' position commands (:func:`sim_hal_text`).
CMD_SIGNALS = tuple(f"{a.lower()}-pos-cmd" for a in AXIS_NAMES)


def record_hal_text(depth: int, channel: int = 0,
                    cmd_signals: tuple[str, ...] = CMD_SIGNALS) -> str:
    """The sampler recording :data:`RECORD` at the end of every servo period.

    ``channel`` > 0: the sampler is already loaded with this channel (HAL loads a
    module once; see :func:`postproc.linuxcnc.run.run_copy` and the writer's logger).
    ``cmd_signals``: the configuration's signals of ``joint.N.motor-pos-cmd``.
    """
    s = f"sampler.{channel}"
    lines = ["# postproc: record the commanded trajectory and the stream every servo period"]
    if channel == 0:
        lines.append(f"loadrt sampler depth={depth} cfg={record_cfg()}")
    for i, (_, _, src) in enumerate(RECORD):
        if src == "=cmd":
            src = "=" + cmd_signals[i]
        lines.append(f"net {src[1:]} => {s}.pin.{i}" if src.startswith("=")
                     else f"net postproc-rec-{i} {src} => {s}.pin.{i}")
    lines += [f"addf {s} servo-thread", ""]
    return "\n".join(lines)


def var_text(machine: Machine) -> str:
    """The interpreter's parameter file: G54 (parameters 5221-5223) from ``setup``."""
    g54 = machine.setup.work_offsets_mm.get("G54", (0.0, 0.0, 0.0))
    return "5220 1.000000\n" + "".join(f"{5221 + i} {v:.6f}\n" for i, v in enumerate(g54))


def tool_table_text(machine: Machine) -> str:
    """``sim.tbl``: one pocket per tool, Z length from ``setup.tool_lengths_mm``."""
    return "".join(f"T{t} P{t} Z{length:.6f} ;\n"
                   for t, length in sorted(machine.setup.tool_lengths_mm.items()))

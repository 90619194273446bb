"""The user's own LinuxCNC INI (``controller.linuxcnc.ini``): read, checked, made headless.

With ``ini`` set, the controller run takes LinuxCNC's motion settings from the user's INI
instead of generating them from the machine file: ``[EMCMOT]`` (servo period), ``[TRAJ]``
(path limits, arc blending, every other planner key), ``[KINS]`` and every ``[AXIS_*]`` and
``[JOINT_*]`` section, key for key. What is replaced, and why:

* ``[DISPLAY]``: the GUI becomes postproc's headless driver.
* homing: ``HOME_SEARCH_VEL``, ``HOME_LATCH_VEL`` = 0 (home in place, at ``HOME``) and
  ``HOME_SEQUENCE`` = 0, since the simulated joints have no switches; ``HOME_OFFSET``,
  ``HOME_USE_INDEX``, ``HOME_IS_SHARED`` and the final-velocity keys are dropped.
* ``[TRAJ]POSITION_FILE`` is dropped (the run never writes into the user's folder).
* ``[RS274NGC]``: ``PARAMETER_FILE`` is postproc's (the G54 offset from the machine file's
  ``setup``, as postproc's own front end reads the program); ``USER_M_PATH`` is the run
  folder (the re-arm M code) before the user's folders; the other keys are kept, paths
  made absolute against the INI's folder.
* ``[EMCIO]TOOL_TABLE`` is postproc's (the machine file's tool lengths).
* ``[HAL]``: with ``ini_hal: sim`` (the default) the user's HAL files are replaced by
  postproc's loop-back joints with a ``pid`` each (:func:`postproc.linuxcnc.sim.sim_hal_text`),
  since a real configuration's HAL files load hardware drivers that cannot run here; with
  ``ini_hal: user`` the user's ``HALFILE`` list runs as it is (for a simulator
  configuration; it must create the ``bias_pins``), ``POSTGUI_HALFILE`` and ``HALUI``
  (run by a GUI) are left out. Either way postproc's stream and recorder HAL files follow.

The INI must describe the machine the machine file describes: :func:`check_against` refuses
a servo period, velocity, acceleration or travel that differs, naming the INI section, key
and both values.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from postproc.config import AXIS_NAMES, Machine
from postproc.errors import InputError

#: Homing keys replaced (home in place) or dropped in every [JOINT_*] section.
HOME_REPLACED = {"HOME_SEARCH_VEL": "0", "HOME_LATCH_VEL": "0", "HOME_SEQUENCE": "0"}
HOME_DROPPED = ("HOME_OFFSET", "HOME_USE_INDEX", "HOME_IGNORE_LIMITS", "HOME_IS_SHARED",
                "HOME_FINAL_VEL", "HOME_INDEX_NO_ENCODER_RESET", "VOLATILE_HOME",
                "LOCKING_INDEXER", "HOME_ABSOLUTE_ENCODER")
#: Sections taken from the user's INI, key for key (the motion and its limits).
KEPT_SECTIONS = ("EMCMOT", "TRAJ", "KINS")
#: Relative tolerance of the limit checks (an INI is typed by hand: 50 vs 50.0001 is a typo).
REL_TOL = 1e-6


class IniError(InputError):
    """The user's INI cannot be used: the message names the file, section, key and value."""

    def __init__(self, message: str, path: str | Path, line: int | None = None):
        where = f"{path}:{line}" if line else str(path)
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class UserIni:
    """A LinuxCNC INI file as LinuxCNC reads it: sections of (key, value, line) entries.

    path : Path, absolute
    text : str, the file's contents (part of the controller run's cache key)
    sections : dict of section name to tuple of (key, value, line)
    """

    path: Path
    text: str
    sections: dict[str, tuple[tuple[str, str, int], ...]]

    def get(self, section: str, key: str) -> tuple[str, int] | None:
        """The first value of ``[section]key`` and its line (LinuxCNC reads the first)."""
        for k, v, line in self.sections.get(section, ()):
            if k == key:
                return v, line
        return None

    def all(self, section: str, key: str) -> list[str]:
        """Every value of a repeated key (``HALFILE``), in order."""
        return [v for k, v, _ in self.sections.get(section, ()) if k == key]

    @property
    def folder(self) -> Path:
        return self.path.parent


def read_ini(path: str | Path) -> UserIni:
    """Read a LinuxCNC INI file (``#`` and ``;`` comment lines, ``KEY = VALUE``).

    Raises
    ------
    IniError
        Unreadable, a line outside a section, a line without ``=``, or ``#INCLUDE``
        (LinuxCNC's start script expands it; postproc does not).
    """
    path = Path(path).resolve()
    try:
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
    except OSError as exc:
        raise IniError(f"cannot read the LinuxCNC INI: {exc.strerror}", path) from None
    return parse_ini(text, path)


def parse_ini(text: str, path: Path) -> UserIni:
    """:func:`read_ini` of a text already read (``path`` names it in messages)."""
    sections: dict[str, list[tuple[str, str, int]]] = {}
    current: str | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line.upper().startswith("#INCLUDE"):
            raise IniError("#INCLUDE is not supported here; give the expanded INI "
                           "(LinuxCNC writes it as <name>.expanded)", path, lineno)
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = line[1:-1].strip()
            sections.setdefault(current, [])
            continue
        if current is None:
            raise IniError(f"{line!r} is outside any [SECTION]", path, lineno)
        if "=" not in line:
            raise IniError(f"{line!r} is not KEY = VALUE", path, lineno)
        key, value = (p.strip() for p in line.split("=", 1))
        sections[current].append((key, value, lineno))
    return UserIni(path=path, text=text,
                   sections={k: tuple(v) for k, v in sections.items()})


def _number(ini: UserIni, section: str, key: str) -> tuple[float, int] | None:
    got = ini.get(section, key)
    if got is None:
        return None
    value, line = got
    try:
        x = float(value)
    except ValueError:
        raise IniError(f"[{section}]{key} = {value!r} is not a number", ini.path, line) \
            from None
    if not math.isfinite(x):
        raise IniError(f"[{section}]{key} = {value!r} is not finite", ini.path, line)
    return x, line


def mm_per_unit(ini: UserIni) -> float:
    """mm per the INI's ``[TRAJ]LINEAR_UNITS`` (mm by default, as LinuxCNC)."""
    got = ini.get("TRAJ", "LINEAR_UNITS")
    if got is None:
        return 1.0
    unit, line = got
    factors = {"mm": 1.0, "metric": 1.0, "inch": 25.4, "in": 25.4, "imperial": 25.4}
    if unit.lower() not in factors:
        raise IniError(f"[TRAJ]LINEAR_UNITS = {unit!r}: expected mm or inch", ini.path, line)
    return factors[unit.lower()]


def check_against(ini: UserIni, machine: Machine) -> None:
    """Refuse an INI whose motion differs from the machine file's (which postproc plans with).

    Checked where the INI sets them: ``[EMCMOT]SERVO_PERIOD`` (required) against
    ``sample_period_s``; ``[TRAJ]MAX_LINEAR_VELOCITY`` against the larger of ``rapid_mm_s``
    and ``feed_max_mm_s`` and ``MAX_LINEAR_ACCELERATION`` against ``acceleration_max_mm_s2``;
    per axis, ``[AXIS_<a>]`` and ``[JOINT_<j>]`` ``MAX_VELOCITY``, ``MAX_ACCELERATION``,
    ``MIN_LIMIT``, ``MAX_LIMIT`` against the axis' ``limits``. Kinematics must be
    ``trivkins`` with 3 joints (joint j is axis X, Y, Z).

    Raises
    ------
    IniError
        Naming the INI file and line, the section and key, the INI's value and the machine
        file's value.
    """
    mfile = Path(machine.source).name if machine.source else machine.name

    def refuse(section, key, line, ini_value, machine_value, machine_key, unit):
        raise IniError(f"[{section}]{key} = {ini_value:g} {unit} but the machine file "
                       f"{mfile} has {machine_key} = {machine_value:g} {unit}: the INI and "
                       "the machine file must describe the same machine", ini.path, line)

    period = _number(ini, "EMCMOT", "SERVO_PERIOD")
    if period is None:
        raise IniError("[EMCMOT]SERVO_PERIOD is missing", ini.path)
    if abs(period[0] - machine.sample_period_s * 1e9) > 0.5:
        refuse("EMCMOT", "SERVO_PERIOD", period[1], period[0], machine.sample_period_s * 1e9,
               "sample_period_s (in ns)", "ns")
    kins = ini.get("KINS", "KINEMATICS")
    joints = _number(ini, "KINS", "JOINTS")
    if kins is None or kins[0].split()[0] != "trivkins" or joints is None \
            or joints[0] != len(AXIS_NAMES):
        raise IniError(f"[KINS] must be KINEMATICS = trivkins with JOINTS = {len(AXIS_NAMES)} "
                       f"(joint j drives axis {' '.join(AXIS_NAMES)}); it has KINEMATICS = "
                       f"{kins[0] if kins else None!r}, JOINTS = "
                       f"{joints[0] if joints else None!r}", ini.path,
                       kins[1] if kins else None)
    f = mm_per_unit(ini)
    unit = "mm" if f == 1.0 else "inch"
    m = machine.motion
    want = {("TRAJ", "MAX_LINEAR_VELOCITY"): (max(m.rapid_mm_s, m.feed_max_mm_s),
                                              "max(motion.rapid_mm_s, motion.feed_max_mm_s)",
                                              "/s"),
            ("TRAJ", "MAX_LINEAR_ACCELERATION"): (m.acceleration_max_mm_s2,
                                                  "motion.acceleration_max_mm_s2", "/s^2")}
    for j, ax in enumerate(machine.axes):
        lim = ax.limits
        for section in (f"AXIS_{ax.name}", f"JOINT_{j}"):
            p = f"axes.{ax.name}.limits"
            want[(section, "MAX_VELOCITY")] = (lim.velocity_mm_s, f"{p}.velocity_mm_s", "/s")
            want[(section, "MAX_ACCELERATION")] = (lim.acceleration_mm_s2,
                                                   f"{p}.acceleration_mm_s2", "/s^2")
            want[(section, "MIN_LIMIT")] = (lim.travel_min_mm, f"{p}.travel_mm[0]", "")
            want[(section, "MAX_LIMIT")] = (lim.travel_max_mm, f"{p}.travel_mm[1]", "")
    for (section, key), (machine_mm, machine_key, per) in want.items():
        got = _number(ini, section, key)
        if got is None:
            continue
        if not math.isclose(got[0] * f, machine_mm, rel_tol=REL_TOL, abs_tol=1e-9):
            refuse(section, key, got[1], got[0], machine_mm / f, machine_key, unit + per)


def _absolute(ini: UserIni, value: str) -> str:
    """A path value of the INI, absolute against its folder (as LinuxCNC resolves it)."""
    if value.startswith("LIB:") or os.path.isabs(value):
        return value
    return str(ini.folder / value)


def run_ini_text(ini: UserIni, machine: Machine, driver: str, halfiles: list[str],
                 user_m_path: str, hal: str) -> str:
    """The INI the headless run uses, made from the user's (module docstring).

    Parameters
    ----------
    ini : UserIni
        Checked with :func:`check_against`.
    machine : Machine
        Travel for the home position.
    driver : str
        ``[DISPLAY]DISPLAY``.
    halfiles : list of str
        postproc's HAL files (``sim.hal`` first when ``hal`` is ``sim``, then the stream
        and the recorder).
    user_m_path : str
        The run folder (the re-arm M code is there).
    hal : str
        ``sim`` or ``user`` (whose HAL files run).

    Returns
    -------
    str
    """
    out = [f"# postproc: headless run made from {ini.path} (see postproc/linuxcnc/ini.py)",
           "[EMC]", "VERSION = 1.1", "DEBUG = 0",
           "[DISPLAY]", f"DISPLAY = {driver}", "CYCLE_TIME = 0.010",
           "[TASK]", *([f"{k} = {v}" for k, v, _ in ini.sections.get("TASK", ())]
                       or ["TASK = milltask", "CYCLE_TIME = 0.001"])]
    user_m = [_absolute(ini, p) for p in ":".join(ini.all("RS274NGC", "USER_M_PATH")).split(":")
              if p]
    out += ["[RS274NGC]", "PARAMETER_FILE = sim.var",
            f"USER_M_PATH = {':'.join([user_m_path, *user_m])}"]
    for k, v, _ in ini.sections.get("RS274NGC", ()):
        if k in ("PARAMETER_FILE", "USER_M_PATH"):
            continue
        out.append(f"{k} = {':'.join(_absolute(ini, p) for p in v.split(':'))}"
                   if k.endswith("_PATH") else f"{k} = {v}")
    out += ["[EMCIO]", "EMCIO = io", "CYCLE_TIME = 0.100", "TOOL_TABLE = sim.tbl"]
    user_hal = [_absolute(ini, h) for h in ini.all("HAL", "HALFILE")] if hal == "user" else []
    out += ["[HAL]", *[f"HALFILE = {h}" for h in user_hal + halfiles]]
    for section in KEPT_SECTIONS:
        out.append(f"[{section}]")
        out += [f"{k} = {v}" for k, v, _ in ini.sections.get(section, ())
                if (section, k) != ("TRAJ", "POSITION_FILE")]
    f = mm_per_unit(ini)
    for j, ax in enumerate(machine.axes):
        out.append(f"[AXIS_{ax.name}]")
        out += [f"{k} = {v}" for k, v, _ in ini.sections.get(f"AXIS_{ax.name}", ())]
        out.append(f"[JOINT_{j}]")
        entries = [(k, v) for k, v, _ in ini.sections.get(f"JOINT_{j}", ())
                   if k not in HOME_REPLACED and k not in HOME_DROPPED and k != "HOME"]
        home = min(max(0.0, ax.limits.travel_min_mm), ax.limits.travel_max_mm) / f
        out += [f"{k} = {v}" for k, v in entries]
        out += [f"HOME = {home:g}", *[f"{k} = {v}" for k, v in HOME_REPLACED.items()]]
    return "\n".join(out) + "\n"

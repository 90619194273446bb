"""Run a program copy in a headless LinuxCNC and record what it commands, every servo period.

LinuxCNC 2.9 uspace, found by trying: as root, ``rtapi_app`` needs ``RTAPI_UID`` set to
an unprivileged uid and ``RTAPI_FIFO_PATH`` to a socket path in a folder that uid may
write (a fresh folder chowned to ``nobody``); ``linuxcnc -r FILE.ini`` starts without a GUI
when ``[DISPLAY]DISPLAY`` names a program on PATH (our :mod:`driver`, run by the system
python3 that has LinuxCNC's ``linuxcnc`` module), and shuts down when it exits. HAL has
one shared-memory segment per machine: two runs must never overlap, so a run takes an
exclusive lock first, and ``halrun -U`` cleans up after a run that was killed.

The run is real time (one servo period of wall time per sample).
"""

from __future__ import annotations

import fcntl
import json
import os
import pwd
import re
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from postproc.errors import InputError
from postproc.linuxcnc import ini as lini
from postproc.linuxcnc import sim
from postproc.linuxcnc.ini import UserIni
from postproc.config import Machine

DRIVER_NAME = "postproc-linuxcnc-driver"
#: The recorder's FIFO depth, servo periods (start-up is buffered until halsampler reads).
RECORD_DEPTH = 16384
#: One path for the whole machine, as HAL's segment is: not under $TMPDIR, which differs
#: between users and sessions (and the tests' subprocesses drop it).
LOCK_PATH = Path("/tmp/postproc-linuxcnc.lock")
#: The one Python with LinuxCNC's modules (Debian's linuxcnc-uspace installs them there).
SYSTEM_PYTHON = "/usr/bin/python3"


class LinuxCNCError(InputError):
    """LinuxCNC is missing, or the headless run failed (exit code 2, no traceback)."""


@dataclass(frozen=True)
class Recording:
    """What the sampler saw, one row per servo period (N periods) from AUTO_RUN to the end.

    position_mm : (N, 3) the joints' position commands X Y Z (``motor-pos-cmd``), mm
    bias : (N, 3) the values on the bias signals (controller output units)
    line : (N,) int64, motion.program-line (line of the program copy being executed)
    gate : (N,) bool, motion.digital-out-NN
    depth, underruns : (N,) int64, streamer.0.curr-depth and streamer.0.underruns
    sample_period_s : float
    version : str, LinuxCNC's version
    """

    position_mm: np.ndarray
    bias: np.ndarray
    line: np.ndarray
    gate: np.ndarray
    depth: np.ndarray
    underruns: np.ndarray
    sample_period_s: float
    version: str

    def __len__(self) -> int:
        return len(self.line)


def linuxcnc_version() -> str:
    """The installed LinuxCNC's version.

    Raises
    ------
    LinuxCNCError
        If LinuxCNC (the ``linuxcnc`` script, ``halcmd``, its Python module) is not installed.
    """
    missing = [b for b in ("linuxcnc", "linuxcnc_var", "halcmd", "halstreamer", "halsampler")
               if shutil.which(b) is None]
    if not missing and not os.path.exists(SYSTEM_PYTHON):
        missing.append(SYSTEM_PYTHON)
    if missing:
        raise LinuxCNCError(
            "the linuxcnc writer runs the program in LinuxCNC to get the motion it will make, "
            f"but LinuxCNC is not installed (missing: {', '.join(missing)}); install "
            "linuxcnc-uspace (Debian/Ubuntu) or leave 'linuxcnc' out of the writers")
    out = subprocess.run(["linuxcnc_var", "LINUXCNCVERSION"], capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


def _prepare_folder() -> tuple[Path, dict[str, str]]:
    work = Path(tempfile.mkdtemp(prefix="postproc-linuxcnc-"))
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)           # the driver runs on the system python3
    env.pop("VIRTUAL_ENV", None)
    env["PATH"] = f"{work}:/usr/bin:/bin:/usr/sbin:/sbin"
    if os.geteuid() == 0:
        uid = pwd.getpwnam("nobody").pw_uid
        os.chown(work, uid, -1)
        os.chmod(work, 0o755)
        env["RTAPI_UID"] = str(uid)
    env["RTAPI_FIFO_PATH"] = str(work / "rtapi_fifo")
    env["HOME"] = str(work)              # LinuxCNC writes ~/.linuxcncrc and friends
    return work, env


def run_copy(files: dict[str, str | bytes], program_name: str, machine: Machine,
             num_dio: int, *, expected_s: float,
             progress: Callable[[float, float], None] | None = None,
             keep: Path | None = None, abort_after_s: float | None = None,
             time_scale: int = 1, user_ini: UserIni | None = None,
             ini_hal: str = "sim", log_to: Path | None = None,
             cmd_signals: tuple[str, ...] = sim.CMD_SIGNALS) -> Recording:
    """Run ``program_name`` (one of ``files``) in a fresh headless LinuxCNC simulator.

    Parameters
    ----------
    files : dict of str to str or bytes
        Files for the configuration folder: the program copy, ``<stem>.hal`` (named
        ``stream.hal`` here), ``<stem>.rearm.hal``, ``<stem>.stream``, the re-arm M code.
    program_name : str
    machine : Machine
        Limits and servo period of the simulator (:mod:`postproc.linuxcnc.sim`).
    num_dio : int
        motion's digital outputs.
    expected_s : float
        Expected duration, s (for the progress bar and the timeout: 3 × + 30 s).
    progress : callable(elapsed_s, expected_s), optional
    keep : Path, optional
        Copy the run folder (logs, samples) there, for debugging.
    abort_after_s : float, optional
        Abort the program that long after its start, then run it again in the same
        LinuxCNC session (both runs are recorded).
    time_scale : int
        Run the motion this many times faster (see :func:`sim.ini_text`); each servo period
        is still one sample at ``machine.sample_period_s``.
    user_ini : UserIni, optional
        Run with the motion settings of the user's INI (checked against ``machine``,
        :mod:`postproc.linuxcnc.ini`) instead of the simulator made from ``machine``.
    ini_hal : str
        With ``user_ini``: ``sim`` (postproc's loop-back joints) or ``user`` (its HAL files).
    log_to : Path, optional
        Where to put the run log when ``stream.hal`` has the writer's logger
        (``halsampler -c 0 -t``, as a user captures it). HAL loads a module once, so the
        logger's ``loadrt sampler`` line gets the recorder's channel appended (channel 1).
    cmd_signals : tuple of str
        The signals of the joints' position commands the recorder samples (the
        simulator's unless ``ini_hal`` is ``user``: the logger's ``cmd_mm`` signals).

    Returns
    -------
    Recording

    Raises
    ------
    LinuxCNCError
        LinuxCNC missing, a LinuxCNC error message, or no end within the timeout.
    """
    version = linuxcnc_version()
    work, env = _prepare_folder()
    files, record_channel = _with_recorder_channel(files)
    if record_channel == 0 and log_to is not None:
        raise LinuxCNCError("log_to needs the writer's logger in stream.hal")
    try:
        for name, data in files.items():
            path = work / name
            if isinstance(data, bytes):
                path.write_bytes(data)
            else:
                path.write_text(data)
            if data[:2] in ("#!", b"#!"):
                path.chmod(0o755)
        driver = Path(__file__).with_name("driver.py").read_text()
        (work / DRIVER_NAME).write_text(driver)
        (work / DRIVER_NAME).chmod(0o755)
        ours = ["stream.hal", "record.hal"]
        if user_ini is None:
            ini = sim.ini_text(machine, DRIVER_NAME, ["sim.hal", *ours], str(work), time_scale)
        else:
            if time_scale != 1:
                raise LinuxCNCError("time_scale needs the simulator made from the machine "
                                    "file, not the user's INI")
            ini = lini.run_ini_text(user_ini, machine, DRIVER_NAME,
                                    (["sim.hal"] if ini_hal == "sim" else []) + ours,
                                    str(work), ini_hal)
        (work / "postproc.ini").write_text(ini)
        (work / "sim.hal").write_text(sim.sim_hal_text(machine, num_dio))
        (work / "record.hal").write_text(sim.record_hal_text(RECORD_DEPTH, record_channel,
                                                                 cmd_signals))
        (work / "sim.var").write_text(sim.var_text(machine))
        (work / "sim.tbl").write_text(sim.tool_table_text(machine))
        timeout_s = 3.0 * expected_s + 30.0
        (work / "postproc_run.json").write_text(json.dumps({
            "program": str(work / program_name), "samples_path": str(work / "samples.txt"),
            "status_path": str(work / "status.txt"), "progress_path": str(work / "progress.txt"),
            "timeout_s": timeout_s, "abort_after_s": abort_after_s,
            "time_scale": time_scale, "record_channel": record_channel,
            "log_path": str(work / "run.log") if record_channel else None}))
        for p in work.iterdir():
            if os.geteuid() == 0:
                os.chown(p, int(env["RTAPI_UID"]), -1)
        try:
            with open(LOCK_PATH, "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)      # one HAL session on this machine at a time
                _run_linuxcnc(work, env, timeout_s + 30.0, expected_s / time_scale, progress)
            status = (work / "status.txt").read_text() if (work / "status.txt").exists() else ""
            if not status.strip().splitlines() or \
                    not status.strip().splitlines()[-1].startswith("done"):
                raise LinuxCNCError(f"the headless LinuxCNC run of {program_name} did not "
                                    f"finish: {status.strip() or 'no status'}")
            rec = _read_samples(work / "samples.txt", machine.sample_period_s, version)
            if log_to is not None:
                shutil.copyfile(work / "run.log", log_to)
            if not np.any(rec.position_mm != rec.position_mm[0]):
                raise LinuxCNCError(f"the headless LinuxCNC run of {program_name} recorded "
                                    f"no motion on the signals {', '.join(cmd_signals)}: "
                                    "with ini_hal: user, controller.linuxcnc.log_signals."
                                    "cmd_mm must name your configuration's signal of "
                                    "joint.N.motor-pos-cmd")
            if not rec.gate.any():       # every program copy raises the gate
                raise LinuxCNCError(f"the headless LinuxCNC run of {program_name} recorded "
                                    f"{len(rec)} servo periods but the gate never went on "
                                    f"(status: {status.strip()})")
            return rec
        except LinuxCNCError as exc:
            kept = Path(tempfile.mkdtemp(prefix="postproc-linuxcnc-failed-"))
            shutil.copytree(work, kept, dirs_exist_ok=True)
            progress_txt = (work / "progress.txt").read_text() if (work / "progress.txt").exists() \
                else ""
            raise LinuxCNCError(f"{exc}; last progress (elapsed s, motion line): "
                                f"{progress_txt.strip() or 'none'}; run folder kept in "
                                f"{kept}") from None
    finally:
        if keep is not None:
            shutil.copytree(work, keep, dirs_exist_ok=True)
        shutil.rmtree(work, ignore_errors=True)


def _with_recorder_channel(files: dict[str, str | bytes]) -> tuple[dict[str, str | bytes], int]:
    """``files`` with the recorder's channel added to the logger's sampler, if it has one.

    Returns the files and the recorder's sampler channel (0: the recorder loads sampler).
    """
    hal = files.get("stream.hal")
    if not isinstance(hal, str):
        return files, 0
    lines = hal.split("\n")
    for i, line in enumerate(lines):
        m = re.fullmatch(r"loadrt sampler depth=(\S+) cfg=(\S+)", line.strip())
        if m:
            lines[i] = (f"loadrt sampler depth={m.group(1)},{RECORD_DEPTH} "
                        f"cfg={m.group(2)},{sim.record_cfg()}")
            return {**files, "stream.hal": "\n".join(lines)}, m.group(1).count(",") + 1
    return files, 0


def _run_linuxcnc(work: Path, env: dict[str, str], timeout_s: float, expected_s: float,
                  progress: Callable[[float, float], None] | None) -> None:
    with open(work / "linuxcnc.log", "wb") as log:
        proc = subprocess.Popen(["linuxcnc", "-r", str(work / "postproc.ini")], cwd=work,
                                env=env, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        t_end = time.monotonic() + timeout_s
        try:
            while proc.poll() is None:
                if time.monotonic() > t_end:
                    raise LinuxCNCError(f"LinuxCNC did not exit within {timeout_s:.0f} s")
                if progress is not None:
                    try:
                        elapsed = float((work / "progress.txt").read_text().split()[0])
                        progress(min(elapsed, expected_s), expected_s)
                    except (OSError, ValueError, IndexError):
                        pass
                time.sleep(0.1)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)      # our own session only
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                subprocess.run(["halrun", "-U"], env=env, cwd=work, capture_output=True)
    if progress is not None:
        progress(expected_s, expected_s)


def _read_samples(path: Path, sample_period_s: float, version: str) -> Recording:
    try:
        d = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as exc:
        raise LinuxCNCError(f"no samples from the headless LinuxCNC run: {exc}") from None
    if d.shape[0] == 0 or d.shape[1] != len(sim.RECORD):
        raise LinuxCNCError(f"the headless LinuxCNC run recorded {d.shape} samples")
    return Recording(position_mm=np.ascontiguousarray(d[:, 0:3]),
                     bias=np.ascontiguousarray(d[:, 3:6]), line=d[:, 6].astype(np.int64),
                     gate=d[:, 7] != 0, depth=d[:, 8].astype(np.int64),
                     underruns=d[:, 9].astype(np.int64), sample_period_s=sample_period_s,
                     version=version)

"""The LinuxCNC output: program copy, segments, stream files, and real headless runs.

The tests marked ``linuxcnc`` run the installed LinuxCNC 2.9 (uspace) headless, as
postproc does (:mod:`postproc.linuxcnc.run`); only they need it, and they skip where it is
not installed (CI installs it). They take HAL's one shared-memory segment: never run them
beside another HAL session.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from postproc.canon import Compensation
from postproc.errors import GCodeError, InputError
from postproc.interp.frontend import parse_program
from postproc.linuxcnc import hal as lhal
from postproc.linuxcnc import program as lprog
from postproc.linuxcnc import reference as lref
from postproc.linuxcnc import verify
from postproc.linuxcnc.run import LinuxCNCError, Recording, linuxcnc_version
from postproc.config import load_machine
from postproc.writers import linuxcnc

ROOT = Path(__file__).resolve().parents[2]
MACHINE = load_machine(ROOT / "machines" / "mill.yaml")

PROGRAM = """%
(postproc linuxcnc test)
G21 G90 G17 G64 P0.01
T1 M6
G0 X2 Y0 Z0
G1 F600 X3 Y1
X4
G4 P0.2
G1 X5 Y2
M2
%
"""


def _segments(text: str):
    return lprog.segments(parse_program(text, MACHINE, "part.ngc"))


def _lines(text: str):
    return [(s.first_line, s.last_line) for s in _segments(text)]


# --------------------------------------------------------------------------- program copy
def test_segments_break_at_dwells_and_task_words():
    assert _lines(PROGRAM) == [(5, 7), (9, 9)]
    text = "G21 G90\nG0 X1\nM8\nG1 F100 X2\nM0\nG61\nG1 X3\nX4\nM2\n"
    assert _lines(text) == [(2, 2), (4, 4), (7, 8)]
    assert [s.restore for s in _segments(text)] == ["G64", "G64", "G61"]


def test_program_without_motion_is_refused():
    with pytest.raises(GCodeError, match="no motion"):
        _segments("G21 G90\nG4 P1\nM2\n")


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_program_copy_adds_only_tagged_lines(eol):
    src = PROGRAM.replace("\n", eol)
    copy = lprog.program_copy(src, _segments(PROGRAM), 3, 0.5, 150)
    lines = copy.splitlines(keepends=True)
    assert all(ln.endswith(eol) for ln in lines)
    assert "".join(ln for ln in lines if lprog.TAG not in ln) == src
    bare = [ln.rstrip("\r\n") for ln in lines]
    i = bare.index("G0 X2 Y0 Z0")
    assert [b.split(" (")[0] for b in bare[i - 4:i]] == ["M65 P3", "M150", "M62 P3", "G61.1"]
    # the program's own path mode (G64 P0.01, in mm or inches) right after the first block
    assert bare[i + 1].startswith("G64 P[0.01 * [#<_metric> + #<_imperial> / 25.4]] ")
    j = bare.index("X4")
    assert [b.split(" (")[0] for b in bare[j + 1:j + 3]] == ["G4 P0.500", "M65 P3"]
    k = bare.index("G1 X5 Y2")
    assert bare[k - 2].startswith("M62 P3 ") and bare[k - 1].startswith("G61.1 ")
    assert bare[k + 1].startswith("G64 P[0.01 ") and bare[k + 2].startswith("G4 P0.500 ")


# --------------------------------------------------------------------------- stream + gate
def test_stream_rows_end_each_segment_with_a_marker_row():
    a, b = np.full((3, 3), 0.5), np.full((2, 3), -1.0)
    rows = lhal.stream_rows([a, b], 2.0)
    assert rows.shape == (7, 4)
    np.testing.assert_array_equal(rows[:, 3], [0, 0, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(rows[[3, 6], :3], 0.0)
    np.testing.assert_array_equal(rows[:3, :3], 1.0)


def _gate(dout: int, marker: int, prev: int) -> int:
    return (lhal.GATE_FUNCTION >> (dout + 2 * marker + 4 * prev)) & 1


def _spy_on_compensate(monkeypatch):
    """Record the ``x0`` each segment's compensate() gets; (that list, the real compensate)."""
    from postproc.nmpfp import compensate as ncomp

    seen = []
    real = ncomp.compensate

    def spy(reference, machine, **kw):
        seen.append(kw.get("x0"))
        return real(reference, machine, **kw)

    monkeypatch.setattr(ncomp, "compensate", spy)
    return seen, real


def test_segments_start_from_the_drive_state_of_an_axis_with_presliding(tmp_path,
                                                                         monkeypatch):
    # pre-sliding on X only: X's state has the bristle as a fifth entry, Y's and Z's not,
    # and the second segment still starts from every axis' own state
    text = (ROOT / "machines" / "mill.yaml").read_text()
    key = "      omega_zero_rad_s: 0.2     # rad/s, Ω_ω\n"
    assert key in text
    path = tmp_path / "mill_presliding.yaml"
    path.write_text(text.replace(key, key + "      presliding_um: 2.0\n", 1))
    m = load_machine(path)
    assert [a.friction.presliding_um for a in m.axes] == [2.0, 0.0, 0.0]
    rec = _recording([300, 300], [30, 20])
    rec = Recording(position_mm=rec.position_mm * np.array([1.0, 0.0, 0.0])
                    + rec.position_mm[:, :1] * np.array([0.0, 0.5, 0.0]), bias=rec.bias,
                    line=rec.line, gate=rec.gate, depth=rec.depth, underruns=rec.underruns,
                    sample_period_s=rec.sample_period_s, version=rec.version)
    cref = lref.from_recording(rec, PROGRAM, _segments(PROGRAM), Path("p.ngc"))
    seen, real = _spy_on_compensate(monkeypatch)
    comp = lref.compensate_segments(cref, m)
    assert len(seen) == 2 and [np.shape(x)[-1] for x in seen[1]] == [5, 4, 4]
    assert np.abs(comp.u_c_V[:, :2]).max() > 0.1


def test_end_wait_option_waits_for_the_end_marker_before_each_gate_drop(tmp_path):
    segs = _segments(PROGRAM)
    opts = {**linuxcnc.options(MACHINE), "digital_in": 5}
    files = lref.copy_files(PROGRAM, segs, "part", [np.ones((3, 3))] * 2, opts, "part.stream")
    copy = [ln.split(" (")[0] for ln in files["part.linuxcnc.ngc"].splitlines()]
    ends = [i for i, ln in enumerate(copy) if ln == "M65 P0"][1:]       # the first: start
    assert len(ends) == 2
    for i in ends:
        assert copy[i - 2:i] == ["G4 P0.500", f"M66 P5 L3 Q{lprog.END_WAIT_S:g}"]
    assert "net postproc-uc-marker => motion.digital-in-05" in files["part.hal"].splitlines()
    assert lref.num_dio(opts) == 6 and lref.num_dio(linuxcnc.options(MACHINE)) == 4
    # off by default: no wait, no net
    files = lref.copy_files(PROGRAM, segs, "part", [np.ones((3, 3))] * 2,
                            linuxcnc.options(MACHINE), "part.stream")
    assert "M66" not in files["part.linuxcnc.ngc"] and "digital-in" not in files["part.hal"]
    # the copy's added lines map back to the user's lines with the wait too
    copy_text = lprog.program_copy(PROGRAM, segs, 0, 0.5, 150, 5)
    gate = np.zeros(80, dtype=bool)
    gate[5:25] = gate[40:70] = True
    line = np.zeros(80, np.int64)
    # the copy's line of the user's line 9, after the first segment's wait
    line[42] = copy_text.splitlines().index("G1 X5 Y2") + 1
    rec = Recording(position_mm=np.cumsum(gate)[:, None] * np.array([1e-3, 0, 0]),
                    bias=np.zeros((80, 3)), line=line, gate=gate, depth=line * 0,
                    underruns=line * 0, sample_period_s=1e-3, version="test")
    cref = lref.from_recording(rec, PROGRAM, segs, Path("part.ngc"), digital_in=5)
    assert cref.reference.line[42 - 4] == 9              # the reference starts at rise - 1
    from postproc.errors import MachineFileError

    with pytest.raises(MachineFileError, match=r"controller\.linuxcnc\.digital_in: must be"):
        linuxcnc.options(_machine_with(tmp_path, "{digital_in: 64}"))


def test_stream_file_reads_back_segment_by_segment(tmp_path):
    import io

    segs = [np.array([[0.1, -0.2, 0.3], [0.25, 0.0, -1.5]]), np.zeros((0, 3)),
            np.array([[-0.125, 2.0, 0.0]])]
    buf = io.StringIO()
    lhal.write_stream_to(buf, lhal.stream_rows(segs, 2.0), "header\ntwo lines")
    (tmp_path / "p.stream").write_text(buf.getvalue())
    back = lhal.read_stream(tmp_path / "p.stream")
    assert [len(b) for b in back] == [2, 0, 1]
    for b, s in zip(back, segs):
        np.testing.assert_allclose(b, 2.0 * s, rtol=1e-9)
    (tmp_path / "cut.stream").write_text(buf.getvalue().rsplit("\n", 2)[0] + "\n")
    with pytest.raises(ValueError, match="cut.stream: the stream does not end with an end row"):
        lhal.read_stream(tmp_path / "cut.stream")


def test_gate_truth_table():
    # plays while the gate is on until the end row, and again on the next rising edge
    assert [_gate(1, 0, 0), _gate(1, 0, 1), _gate(1, 1, 0), _gate(1, 1, 1)] == [1, 1, 1, 0]
    assert not any(_gate(0, m, p) for m in (0, 1) for p in (0, 1))
    assert (lhal.DELAY_FUNCTION >> 1) & 1 and not lhal.DELAY_FUNCTION & 1


def _recording(segment_periods, gaps, n_pre=5) -> Recording:
    gate = [False] * n_pre
    for on, off in zip(segment_periods, gaps):
        gate += [True] * on + [False] * off
    n = len(gate)
    pos = np.cumsum(np.asarray(gate, dtype=float))[:, None] * np.array([1e-3, 0, 0])
    return Recording(position_mm=pos, bias=np.zeros((n, 3)), line=np.zeros(n, np.int64),
                     gate=np.asarray(gate), depth=np.zeros(n, np.int64),
                     underruns=np.zeros(n, np.int64), sample_period_s=0.001, version="test")


def test_from_recording_finds_the_segments():
    segs = _segments(PROGRAM)
    cref = lref.from_recording(_recording([100, 60], [30, 20]), PROGRAM, segs, Path("p.ngc"))
    # reference starts one period before the first gate sample; rows from the next period
    np.testing.assert_array_equal(cref.segments, [[2, 101 - lref.MARGIN_PERIODS],
                                                  [132, 191 - lref.MARGIN_PERIODS]])
    assert len(cref.reference) == 1 + 100 + 30 + 60
    with pytest.raises(InputError, match="1 gate segment"):
        lref.from_recording(_recording([100], [30]), PROGRAM, segs, Path("p.ngc"))


def _smooth(x0_mm, x1_mm, n):
    s = np.linspace(0.0, 1.0, n)
    return x0_mm + (x1_mm - x0_mm) * (3 * s ** 2 - 2 * s ** 3)


def test_segment_is_solved_from_the_state_the_drive_is_left_in(monkeypatch):
    # segment 1 stops moving just before its end, so u_c ramps to 0 while the drive still
    # lags; over the short pause (u_c = 0) stiction holds it off the reference with the
    # integrator loaded: segment 2 must be solved from that state, not from rest
    from postproc.drive.model import machine_models, simulate_axis

    pre, on, gap, post = 5, 212, 30, 20
    x = np.concatenate([np.zeros(pre + 10), _smooth(0.0, 0.5, 200), np.full(on + gap - 200, 0.5),
                        _smooth(0.5, 0.0, 200), np.zeros(on - 210 + post)])
    gate = np.zeros(pre + 2 * on + gap + post, dtype=bool)
    gate[pre:pre + on] = gate[pre + on + gap:pre + 2 * on + gap] = True
    n = len(gate)
    pos = np.zeros((n, 3))
    pos[:, 0] = x[:n]
    z = np.zeros(n, np.int64)
    rec = Recording(position_mm=pos, bias=np.zeros((n, 3)), line=z, gate=gate, depth=z,
                    underruns=z, sample_period_s=0.001, version="test")
    cref = lref.from_recording(rec, PROGRAM, _segments(PROGRAM), Path("p.ngc"))
    seen, real = _spy_on_compensate(monkeypatch)
    comp = lref.compensate_segments(cref, MACHINE, lag_share=0.0)      # eq. 14's cost
    assert len(seen) == 2
    R = cref.reference.position_mm[:, 0]
    m = machine_models(MACHINE)[0]
    (_, _), (a1, b1) = cref.segments
    r = simulate_axis(m, R[:a1 + 1], comp.u_c_V[:a1 + 1, 0])
    carried = np.array([r.position_mm[a1], r.omega_rad_s[a1], r.q_V[a1 - 1], R[a1 - 1]])
    assert abs(carried[0] - R[a1]) > 1e-3 and abs(carried[2]) > 1e-2   # not at rest
    np.testing.assert_allclose(np.asarray(seen[1])[0], np.atleast_2d(carried), atol=1e-12)
    # and it pays: on the nominal model, segment 2's cost (P - P*, eq. 14) is lower than
    # with the same segment solved as if the drive started at rest
    sub = lref.Reference(t_s=cref.reference.t_s[a1:b1] - cref.reference.t_s[a1],
                         position_mm=cref.reference.position_mm[a1:b1],
                         line=cref.reference.line[a1:b1], sample_period_s=0.001, source="p")
    from_rest = comp.u_c_V.copy()
    from_rest[a1:b1] = real(sub, MACHINE).u_c_V
    ideal = simulate_axis(m, R[a1:], friction=False).position_mm

    def cost(uc):
        return np.sum((simulate_axis(m, R, uc[:, 0]).position_mm[a1:] - ideal) ** 2)

    assert cost(comp.u_c_V) < 0.95 * cost(from_rest)


def test_write_files_and_misaligned_compensation_refused(tmp_path):
    segs = _segments(PROGRAM)
    cref = lref.from_recording(_recording([100, 60], [30, 20]), PROGRAM, segs, Path("p.ngc"))
    n = len(cref.reference)
    uc = np.zeros((n, 3))
    for a, b in cref.segments:
        uc[a:b] = np.linspace(0.0, 0.3, b - a)[:, None] * np.array([1, -1, 0.5])
    comp = Compensation(cref.reference, uc, uc, uc)
    opts = {**linuxcnc.options(MACHINE), "output_scale_per_V": 0.5, "digital_out": 2}
    files = linuxcnc.write_files(comp, cref, tmp_path, "part", opts)
    assert sorted(f.name for f in files) == sorted(
        ["part.linuxcnc.ngc", "part.hal", "part.rearm.hal", "part.stream", "M150"])
    rows = np.loadtxt(tmp_path / "part.stream", comments="#")
    (a0, b0), (a1, b1) = cref.segments
    np.testing.assert_allclose(rows[:b0 - a0, :3], 0.5 * uc[a0:b0], atol=1e-9)
    np.testing.assert_allclose(rows[b0 - a0 + 1:-1, :3], 0.5 * uc[a1:b1], atol=1e-9)
    hal = (tmp_path / "part.hal").read_text().splitlines()
    assert f"loadrt streamer depth={len(rows) + 1} cfg=fffb" in hal
    assert "addf streamer.0 servo-thread 1" in hal
    assert "net postproc-uc-dout motion.digital-out-02 => postproc-gate.in-0 " \
           "postproc-gate-prev.in-0" in hal
    assert "net postproc-uc-preroll postproc-preroll.out => motion.feed-inhibit" in hal
    assert "setp postproc-preroll.width 0.1" in hal
    rearm = (tmp_path / "part.rearm.hal").read_text().splitlines()
    # out of the thread before it is unloaded; re-filled last
    assert rearm.index("delf streamer.0 servo-thread") < rearm.index("unloadrt streamer")
    assert rearm[-1] == "loadusr -w halstreamer part.stream"
    opts0 = {**opts, "preroll_s": 0.0}
    linuxcnc.write_files(comp, cref, tmp_path, "part", opts0)
    assert "feed-inhibit" not in (tmp_path / "part.hal").read_text()
    assert (tmp_path / "M150").stat().st_mode & 0o111
    shifted = Compensation(cref.reference.__class__(
        t_s=cref.reference.t_s, position_mm=cref.reference.position_mm + 1e-3,
        line=cref.reference.line, sample_period_s=0.001), uc, uc, uc)
    with pytest.raises(InputError, match="not computed on LinuxCNC's trajectory"):
        linuxcnc.write_files(shifted, cref, tmp_path, "part", opts)


def test_missing_linuxcnc_is_refused_with_exit_2(tmp_path, monkeypatch):
    (tmp_path / "prog").mkdir()
    prog = tmp_path / "prog" / "part.ngc"
    prog.write_text(PROGRAM)
    env = {"PATH": str(tmp_path), "PYTHONPATH": str(ROOT),
           "XDG_CACHE_HOME": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-m", "postproc", str(prog), "--machine",
                        str(ROOT / "machines" / "mill.yaml"), "--writers", "linuxcnc",
                        "--quiet"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "LinuxCNC is not installed" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in prog.parent.iterdir()) == ["part.ngc"]


# --------------------------------------------------------------------------- the user's INI
USER_INI = ROOT / "tests" / "linuxcnc_config" / "mill.ini"


def _machine_with(tmp_path: Path, linuxcnc_opts: str):
    """mill.yaml with a ``controller.linuxcnc`` mapping (YAML flow text), in tmp_path."""
    text = (ROOT / "machines" / "mill.yaml").read_text().replace(
        "\ncontroller:\n", f"\ncontroller:\n  linuxcnc: {linuxcnc_opts}\n")
    path = tmp_path / "mill_ini.yaml"
    path.write_text(text)
    return load_machine(path)


def _ini_copy(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    text = USER_INI.read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / "user.ini"
    path.write_text(text)
    (tmp_path / "mill_sim.hal").write_text((USER_INI.parent / "mill_sim.hal").read_text())
    return path


def test_ini_key_is_resolved_and_checked_at_load(tmp_path):
    from postproc.errors import MachineFileError

    _ini_copy(tmp_path)
    m = _machine_with(tmp_path, "{ini: user.ini}")      # relative to the machine file
    assert m.controller.options["linuxcnc"]["ini"] == str(tmp_path / "user.ini")
    assert linuxcnc.options(m)["ini_hal"] == "sim"
    with pytest.raises(MachineFileError, match=r"controller\.linuxcnc\.ini: no such file"):
        _machine_with(tmp_path, "{ini: nowhere.ini}")
    with pytest.raises(MachineFileError, match=r"controller\.linuxcnc\.ini: must be a file"):
        _machine_with(tmp_path, "{ini: 3}")
    m = _machine_with(tmp_path, "{ini: user.ini, ini_hal: gui}")
    with pytest.raises(MachineFileError, match=r"controller\.linuxcnc\.ini_hal.*sim, user"):
        linuxcnc.options(m)


def test_user_ini_matching_the_machine_file_passes():
    from postproc.linuxcnc import ini as lini

    ini = lini.read_ini(USER_INI)
    lini.check_against(ini, MACHINE)
    assert ini.all("HAL", "HALFILE") == ["mill_sim.hal"]
    assert ini.get("JOINT_2", "MAX_LIMIT") == ("50", ini.get("JOINT_2", "MAX_LIMIT")[1])


@pytest.mark.parametrize("old, new, message", [
    ("SERVO_PERIOD = 1000000", "SERVO_PERIOD = 500000",
     r"\[EMCMOT\]SERVO_PERIOD = 500000 ns but the machine file mill.yaml has "
     r"sample_period_s \(in ns\) = 1e\+06 ns"),
    ("MAX_ACCELERATION = 200\nBACKLASH = 0.000\nINPUT_SCALE = 4000\nOUTPUT_SCALE = 1.000\n"
     "MIN_LIMIT = -100", "MAX_ACCELERATION = 250\nBACKLASH = 0.000\nINPUT_SCALE = 4000\n"
     "OUTPUT_SCALE = 1.000\nMIN_LIMIT = -100",
     r"\[JOINT_1\]MAX_ACCELERATION = 250 mm/s\^2 but .* axes\.Y\.limits\.acceleration_mm_s2 = 200"),
    ("MAX_LINEAR_VELOCITY = 50", "MAX_LINEAR_VELOCITY = 40",
     r"\[TRAJ\]MAX_LINEAR_VELOCITY = 40 mm/s .*max\(motion\.rapid_mm_s, "
     r"motion\.feed_max_mm_s\) = 50"),
    ("[AXIS_Z]\nMAX_VELOCITY = 50\nMAX_ACCELERATION = 200\nMIN_LIMIT = -100\nMAX_LIMIT = 50",
     "[AXIS_Z]\nMAX_VELOCITY = 50\nMAX_ACCELERATION = 200\nMIN_LIMIT = -100\nMAX_LIMIT = 60",
     r"\[AXIS_Z\]MAX_LIMIT = 60 mm .* axes\.Z\.limits\.travel_mm\[1\] = 50"),
    ("KINEMATICS = trivkins", "KINEMATICS = corexykins", r"\[KINS\] must be .*corexykins"),
    ("SERVO_PERIOD = 1000000", "SERVO_PERIOD = fast", r"\[EMCMOT\]SERVO_PERIOD = 'fast' is not"),
])
def test_user_ini_differing_from_the_machine_file_is_refused(tmp_path, old, new, message):
    from postproc.linuxcnc import ini as lini

    path = _ini_copy(tmp_path, (old, new))
    ini = lini.read_ini(path)
    with pytest.raises(lini.IniError, match=message) as err:
        lini.check_against(ini, MACHINE)
    # file:line of the offending key: the line the edit changed
    lineno = next(i for i, (a, b) in enumerate(zip(USER_INI.read_text().splitlines(),
                                                    path.read_text().splitlines()), 1) if a != b)
    assert str(err.value).startswith(f"{path}:{lineno}: ")


def test_user_ini_in_inches_is_converted(tmp_path):
    from postproc.linuxcnc import ini as lini

    text = USER_INI.read_text()
    for key in ("MAX_LINEAR_VELOCITY", "MAX_LINEAR_ACCELERATION", "MAX_VELOCITY",
                "MAX_ACCELERATION", "MIN_LIMIT", "MAX_LIMIT"):
        lines = []
        for ln in text.splitlines():
            k, _, v = ln.partition(" = ")
            lines.append(f"{k} = {float(v) / 25.4!r}" if k == key else ln)
        text = "\n".join(lines)
    path = tmp_path / "inch.ini"
    path.write_text(text.replace("LINEAR_UNITS = mm", "LINEAR_UNITS = inch"))
    lini.check_against(lini.read_ini(path), MACHINE)
    path.write_text(text)                       # the same numbers read as mm: refused
    with pytest.raises(lini.IniError, match=r"MAX_LINEAR_VELOCITY = 1\.9685 mm/s"):
        lini.check_against(lini.read_ini(path), MACHINE)


def test_headless_ini_keeps_the_users_motion_and_replaces_the_rest():
    from postproc.linuxcnc import ini as lini

    ini = lini.read_ini(USER_INI)
    for hal, first in (("sim", "sim.hal"), ("user", str(USER_INI.parent / "mill_sim.hal"))):
        text = lini.run_ini_text(ini, MACHINE, "drv", ["sim.hal", "stream.hal", "record.hal"]
                                 if hal == "sim" else ["stream.hal", "record.hal"], "/run", hal)
        run = lini.parse_ini(text, Path("run.ini"))
        assert run.all("HAL", "HALFILE")[0] == first
        assert run.all("HAL", "HALFILE")[-2:] == ["stream.hal", "record.hal"]
        assert run.get("HAL", "POSTGUI_HALFILE") is None and run.get("HAL", "HALUI") is None
        assert run.get("DISPLAY", "DISPLAY")[0] == "drv"
        for section in ("EMCMOT", "TRAJ", "KINS", "AXIS_X", "AXIS_Z"):
            want = [(k, v) for k, v, _ in ini.sections[section] if k != "POSITION_FILE"]
            assert [(k, v) for k, v, _ in run.sections[section]] == want
        j2 = dict((k, v) for k, v, _ in run.sections["JOINT_2"])
        assert j2["FERROR"] == "1.27" and j2["INPUT_SCALE"] == "4000"
        assert (j2["HOME_SEARCH_VEL"], j2["HOME_LATCH_VEL"], j2["HOME_SEQUENCE"]) == ("0",) * 3
        assert "HOME_OFFSET" not in j2 and "HOME_IS_SHARED" not in j2
        assert run.get("RS274NGC", "PARAMETER_FILE")[0] == "sim.var"
        assert run.get("RS274NGC", "USER_M_PATH")[0] == "/run"


def test_cache_key_includes_the_ini(tmp_path):
    from postproc.linuxcnc import ini as lini

    plain = _ini_copy(tmp_path)
    k_sim = lref.ini_key(lini.read_ini(plain), "sim")
    k_user = lref.ini_key(lini.read_ini(plain), "user")
    assert k_sim != k_user and k_sim["text"] == k_user["text"]
    (tmp_path / "mill_sim.hal").write_text("# changed\n")
    assert lref.ini_key(lini.read_ini(plain), "user") != k_user      # its HAL file counts
    assert lref.ini_key(lini.read_ini(plain), "sim") == k_sim        # ... only when it runs
    _ini_copy(tmp_path, ("DEFAULT_LINEAR_VELOCITY = 20", "DEFAULT_LINEAR_VELOCITY = 10"))
    assert lref.ini_key(lini.read_ini(plain), "sim") != k_sim


def test_job_refuses_a_mismatching_ini_with_exit_2(tmp_path):
    (tmp_path / "prog").mkdir()
    prog = tmp_path / "prog" / "part.ngc"
    prog.write_text(PROGRAM)
    _ini_copy(tmp_path, ("SERVO_PERIOD = 1000000", "SERVO_PERIOD = 250000"))
    machine = _machine_with(tmp_path, "{ini: user.ini}")
    env = {"PATH": str(tmp_path), "PYTHONPATH": str(ROOT),
           "XDG_CACHE_HOME": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-m", "postproc", str(prog), "--machine",
                        machine.source, "--writers", "linuxcnc", "--quiet"],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "user.ini:29: [EMCMOT]SERVO_PERIOD = 250000 ns but the machine file " \
           "mill_ini.yaml has sample_period_s (in ns) = 1e+06 ns" in r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in prog.parent.iterdir()) == ["part.ngc"]


# --------------------------------------------------------------------------- real LinuxCNC
def _have_linuxcnc() -> bool:
    try:
        linuxcnc_version()
    except LinuxCNCError:
        return False
    return subprocess.run(["/usr/bin/python3", "-c", "import linuxcnc"],
                          capture_output=True).returncode == 0


needs_linuxcnc = pytest.mark.skipif(not _have_linuxcnc(), reason="LinuxCNC not installed")


def _job(tmp_path: Path, stem: str, machine: Path = ROOT / "machines" / "mill.yaml"):
    """The main job with the linuxcnc writer on a sample part; its outputs and run."""
    work = tmp_path / stem
    work.mkdir()
    shutil.copy(ROOT / "samples" / f"{stem}.nc", work)
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(tmp_path),
           "OPENBLAS_NUM_THREADS": "1", "HOME": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "postproc", str(work / f"{stem}.nc"),
                        "--machine", str(machine), "--writers",
                        "linuxcnc", "--quiet", "--no-plot"], capture_output=True, text=True,
                       env=env)
    assert r.returncode == 0, r.stderr
    return work


def _streamed(work: Path, stem: str, cref) -> Compensation:
    """u_c as the written stream holds it, on the controller reference."""
    comp = verify.streamed(work, stem, cref)
    for (a, b), rows in zip(cref.segments, lhal.read_stream(work / f"{stem}.stream")):
        # a segment's rows stop at its last non-zero u_c, before the gate drops (the end
        # row's zeros hold the bias from there)
        assert len(rows) <= b - a - lref.END_MARGIN_S / cref.reference.sample_period_s + 1e-9
        assert len(rows) == 0 or np.any(rows[-1] != 0)
    return comp


@needs_linuxcnc
@pytest.mark.slow
@pytest.mark.parametrize("stem", ["fan", "pocket"])
def test_stream_reaches_the_drive_in_step_with_linuxcnc(tmp_path, monkeypatch, stem):
    # fan runs with the logger (controller.linuxcnc.log), which must not change the motion
    machine = _machine_with(tmp_path, "{log: true}") if stem == "fan" else MACHINE
    work = _job(tmp_path, stem, Path(machine.source))
    before = hashlib.sha256((ROOT / "samples" / f"{stem}.nc").read_bytes()).hexdigest()
    assert hashlib.sha256((work / f"{stem}.nc").read_bytes()).hexdigest() == before
    report = (work / f"{stem}.report.json").read_text()
    assert '"source": "linuxcnc"' in report
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cref = lref.controller_reference(work / f"{stem}.nc", machine, linuxcnc.options(machine),
                                     expected_s=40.0)
    assert cref.cached                       # the job's run, not a new one
    comp = _streamed(work, stem, cref)
    assert np.max(np.abs(comp.u_c_V)) > 0.1
    # every segment starts and ends at u_c = 0 within the drive's rate limit Δū
    du = MACHINE.nmpfp.du_max_V + 1e-8      # the stream prints 9 significant digits
    assert np.abs(np.diff(comp.u_c_V, axis=0)).max() <= du
    for a, b in cref.segments:
        assert np.abs(comp.u_c_V[a]).max() <= du and np.all(comp.u_c_V[b - 1] == 0)
    log = tmp_path / f"{stem}.log" if stem == "fan" else None
    chk = verify.replay(work, stem, machine, comp, cref, log_to=log)
    assert chk.max_position_diff_mm < 1e-6   # LinuxCNC repeats the motion
    assert np.all(np.abs(chk.lag_periods) <= 2), chk.lag_periods
    assert chk.max_error < 1e-5              # halsampler prints 6 decimals
    assert chk.rows_left == 0
    assert chk.underruns <= 2
    if log is not None:
        _check_run_log(log, chk.recording, comp, cref, machine)


def _check_run_log(path: Path, rec: Recording, comp: Compensation, cref, machine) -> None:
    """The logger's rows line up with the recorder's and with the stream."""
    from postproc.identify.log import read_run_log

    log = read_run_log(path, machine.sample_period_s, 10.0)
    # one log row per recorded servo period, from the same first period, over the program
    # (the two halsamplers are stopped one after the other: either may end a few rows later)
    n = min(len(rec), len(log))
    assert n > np.flatnonzero(rec.gate)[-1] + 1
    rec = Recording(*(getattr(rec, f)[:n] for f in ("position_mm", "bias", "line", "gate",
                                                    "depth", "underruns")),
                    sample_period_s=rec.sample_period_s, version=rec.version)
    np.testing.assert_allclose(log.cmd_mm[:n], rec.position_mm, rtol=0, atol=1e-6)
    # the loop-back simulator's feedback: the command, copied after motion in the period
    np.testing.assert_allclose(log.meas_mm[:n], rec.position_mm, rtol=0, atol=1e-6)
    # u_c as applied: the bias the pid saw, and the stream row for its sample
    np.testing.assert_allclose(log.uc_V[:n], rec.bias, rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.u_V[:n], rec.bias, rtol=0, atol=1e-6)   # zero pid gains
    logged = Recording(position_mm=log.cmd_mm[:n], bias=log.uc_V[:n], line=rec.line,
                       gate=rec.gate, depth=rec.depth, underruns=rec.underruns,
                       sample_period_s=rec.sample_period_s, version=rec.version)
    chk = verify.measure(logged, comp, cref)
    assert chk.lag_periods.tolist() == [0] and chk.max_error < 1e-5
    assert np.abs(log.uc_V).max() > 0.1


@needs_linuxcnc
@pytest.mark.slow
def test_aborted_run_leaves_no_stale_rows(tmp_path, monkeypatch):
    work = _job(tmp_path, "fan")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cref = lref.controller_reference(work / "fan.nc", MACHINE, linuxcnc.options(MACHINE),
                                     expected_s=20.0)
    comp = _streamed(work, "fan", cref)
    names = ["fan.linuxcnc.ngc", "fan.hal", "fan.rearm.hal", "fan.stream", "M150"]
    files = lref.run_files({n: (work / n).read_text() for n in names}, "fan")
    from postproc.linuxcnc.run import run_copy
    rec = run_copy(files, names[0], MACHINE, 4, expected_s=20.0, abort_after_s=4.0)
    rises = np.flatnonzero(np.diff(rec.gate.astype(np.int8)) == 1) + 1
    assert len(rises) == 2                   # the aborted run and the full one
    n_rows = len(np.loadtxt(work / "fan.stream", comments="#"))
    # the abort left the stream half played in the FIFO ...
    assert 1000 < rec.depth[rises[0] + 3000] < n_rows - 1000
    # ... the next run's re-arm emptied and re-filled it
    assert rec.depth[rises[1] - 1] == n_rows
    mid = rises[1] - 50
    second = Recording(*(getattr(rec, f)[mid:] for f in ("position_mm", "bias", "line",
                                                          "gate", "depth", "underruns")),
                       sample_period_s=rec.sample_period_s, version=rec.version)
    chk = verify.measure(second, comp, cref)
    # ... and the next run played its own stream from its first row
    assert chk.lag_periods.tolist() == [0]
    assert chk.max_error < 1e-5 and chk.rows_left == 0 and chk.underruns <= 2


def test_progress_bar_shows_the_remaining_time():
    import io

    from postproc.progress import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    bar = Progress("LinuxCNC run", stream=out)
    bar.t0 -= 2.0                       # 2 s elapsed at a quarter: 6 s left
    bar(250, 1000)
    assert "6.0 s left" in out.getvalue()
    bar(1000, 1000)
    assert out.getvalue().rstrip().endswith("s") and "left" not in out.getvalue().split("\r")[-1]


SHORT_PROGRAM = """G21 G90 G17 G64 P0.05
G0 X0 Y0 Z0
G1 F900 X4 Y1
X6 Y4
G2 X10 Y4 I2 J0
G1 X12 Y0
M2
"""


def _motion_end(cref) -> int:
    """The last sample at which the commanded position still changes."""
    p = cref.reference.position_mm
    return int(np.flatnonzero(np.any(p != p[-1], axis=1))[-1])


@needs_linuxcnc
@pytest.mark.slow
def test_reference_from_the_users_own_ini(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    prog = tmp_path / "short.ngc"
    prog.write_text(SHORT_PROGRAM)
    generated = lref.controller_reference(prog, MACHINE, linuxcnc.options(MACHINE),
                                          expected_s=5.0)
    # the same machine in the user's INI, its own HAL files running: the same motion
    own = _machine_with(tmp_path, f"{{ini: {USER_INI}, ini_hal: user}}")
    cref = lref.controller_reference(prog, own, linuxcnc.options(own), expected_s=5.0)
    assert not cref.cached                   # the INI is part of the cache key
    # (the recordings end after the settle dwell, which task times: compare the motion)
    n = _motion_end(generated) + 1
    assert _motion_end(cref) + 1 == n
    np.testing.assert_array_equal(cref.reference.position_mm[:n],
                                  generated.reference.position_mm[:n])
    # a planner key only the INI has reaches LinuxCNC (its blending off: a longer run)
    _ini_copy(tmp_path, ("MAX_LINEAR_ACCELERATION = 200",
                         "MAX_LINEAR_ACCELERATION = 200\nARC_BLEND_ENABLE = 0"))
    no_blend = _machine_with(tmp_path, "{ini: user.ini}")
    cref = lref.controller_reference(prog, no_blend, linuxcnc.options(no_blend),
                                     expected_s=5.0)
    assert _motion_end(cref) > _motion_end(generated) + 10
    assert lref.controller_reference(prog, no_blend, linuxcnc.options(no_blend),
                                     expected_s=5.0).cached


# --------------------------------------------------------------------------- the run logger
def test_logger_samples_the_run_log_columns_in_order():
    opts = {**linuxcnc.options(MACHINE), "log": True}
    segs = _segments(PROGRAM)
    files = lref.copy_files(PROGRAM, segs, "part", [np.zeros((4, 3))] * len(segs), opts,
                            "part.stream")
    hal = files["part.hal"].splitlines()
    loadrt = hal.index("loadrt sampler depth=16384 cfg=" + "f" * 12)
    nets = [ln for ln in hal[loadrt:] if ln.startswith("net ")]
    want = [sig for a in "xyz" for sig in (f"{a}-pos-cmd", f"{a}-pos-fb", f"{a}-output",
                                           f"postproc-uc-{a}")]
    assert nets == [f"net {sig} => sampler.0.pin.{i}" for i, sig in enumerate(want)]
    assert hal[-1] == "addf sampler.0 servo-thread"       # after the pid: this period's u
    assert "halsampler -c 0 -t > part.log" in files["part.hal"]
    assert "scale" not in files["part.hal"]
    # controller units: u and u_c are divided by output_scale_per_V on their way to the log
    files = lref.copy_files(PROGRAM, segs, "part", [np.zeros((4, 3))] * len(segs),
                            {**opts, "output_scale_per_V": 4.0,
                             "log_signals": {"u_V": "{axis}-dac"}}, "part.stream")
    hal = files["part.hal"].splitlines()
    assert "net postproc-log-u-y => sampler.0.pin.6" in hal
    assert "net y-dac => postproc-log-u-y.in" in hal and "setp postproc-log-u-y.gain 0.25" in hal
    assert hal.index("addf postproc-log-uc-z servo-thread") < hal.index("addf sampler.0 "
                                                                        "servo-thread")
    # off by default; the controller run never has it (it does not change the motion)
    assert "sampler" not in lref.copy_files(PROGRAM, segs, "part", [np.zeros((4, 3))] * 2,
                                            linuxcnc.options(MACHINE), "s")["part.hal"]


def test_logger_options_are_checked(tmp_path):
    from postproc.errors import MachineFileError

    m = _machine_with(tmp_path, "{log: yes please}")
    with pytest.raises(MachineFileError, match=r"controller\.linuxcnc\.log: must be true"):
        linuxcnc.options(m)
    m = _machine_with(tmp_path, "{log: true, log_signals: {u_V: out}}")
    with pytest.raises(MachineFileError, match=r"log_signals.*same name twice"):
        linuxcnc.options(m)
    m = _machine_with(tmp_path, "{log: true, log_signals: {uc_V: '{axis}-uc'}}")
    with pytest.raises(MachineFileError, match=r"log_signals: has unknown key 'uc_V'"):
        linuxcnc.options(m)


def test_controller_run_adds_its_recorder_to_the_loggers_sampler():
    from postproc.linuxcnc import run as lrun
    from postproc.linuxcnc import sim

    files, channel = lrun._with_recorder_channel({"stream.hal": "a\nloadrt sampler depth=100 "
                                                  "cfg=ffff\nb\n"})
    assert channel == 1
    assert files["stream.hal"].splitlines()[1] == (f"loadrt sampler depth=100,"
                                                   f"{lrun.RECORD_DEPTH} cfg=ffff,"
                                                   f"{sim.record_cfg()}")
    assert lrun._with_recorder_channel({"stream.hal": "a\n"})[1] == 0
    rec = sim.record_hal_text(10, 1)
    assert "loadrt" not in rec and "addf sampler.1 servo-thread" in rec


def test_virtual_cnc_stands_in_for_the_drive():
    from postproc.config import NOMINAL
    from postproc.identify.log import IdentLog
    from postproc.linuxcnc.standin import drive_stand_in
    from postproc.plant.simulator import simulate

    n = 1200
    cmd = np.zeros((n, 3))
    cmd[100:1100, 0] = _smooth(0.0, 2.0, 1000)
    cmd[1100:, 0] = 2.0
    uc = np.zeros((n, 3))
    uc[100:1100, 0] = 0.3
    ones = np.ones(3, dtype=bool)
    log = IdentLog(t_s=5.0 + np.arange(n) * 1e-3, cmd_mm=cmd, meas_mm=cmd.copy(),
                   u_V=uc.copy(), present=ones, sample_period_s=1e-3, source="sim.log",
                   uc_V=uc)
    out, resp = drive_stand_in(log, MACHINE, NOMINAL)
    # LinuxCNC's columns stay; the drive's come from the plant run on them
    np.testing.assert_array_equal(out.cmd_mm, cmd)
    np.testing.assert_array_equal(out.uc_V, uc)
    np.testing.assert_array_equal(out.t_s, log.t_s)
    ref = lref.Reference(t_s=np.arange(n) * 1e-3, position_mm=cmd, line=np.zeros(n, np.int64),
                         sample_period_s=1e-3)
    again = simulate(ref, MACHINE, NOMINAL, u_c_V=uc)
    np.testing.assert_array_equal(out.meas_mm, again.measured_mm)
    np.testing.assert_array_equal(out.u_V, again.u_a_V)
    assert np.abs(out.meas_mm[:, 0] - cmd[:, 0]).max() > 1e-3      # a drive that lags
    with pytest.raises(ValueError, match="with u_c"):
        drive_stand_in(IdentLog(t_s=log.t_s, cmd_mm=cmd, meas_mm=cmd, u_V=uc, present=ones,
                                sample_period_s=1e-3), MACHINE, NOMINAL)


def test_stream_rate_bound_option(tmp_path):
    # a reversal: u_c must swing by the friction step, at most du_max_V per period
    n_pre, n = 5, 700
    x = np.concatenate([np.zeros(60), _smooth(0.0, 0.4, 250), _smooth(0.4, 0.0, 250),
                        np.zeros(n - 560)])
    gate = np.zeros(n_pre + n + 20, dtype=bool)
    gate[n_pre:n_pre + n] = True
    pos = np.zeros((len(gate), 3))
    pos[n_pre:n_pre + n, 0] = x
    z = np.zeros(len(gate), np.int64)
    rec = Recording(position_mm=pos, bias=np.zeros_like(pos), line=z, gate=gate, depth=z,
                    underruns=z, sample_period_s=0.001, version="test")
    one = "G21 G90\nG1 F600 X1\nX0\nM2\n"
    cref = lref.from_recording(rec, one, _segments(one), Path("p.ngc"))
    rates = {}
    for du in (None, 0.01):
        uc = lref.compensate_segments(cref, MACHINE, du_max_V=du).u_c_V[:, 0]
        rates[du] = np.abs(np.diff(uc)).max()
    assert rates[0.01] <= 0.01 + 1e-9 < rates[None] <= MACHINE.nmpfp.du_max_V + 1e-9
    from postproc.errors import MachineFileError

    m = _machine_with(tmp_path, "{du_max_V: 0}")
    with pytest.raises(MachineFileError, match=r"controller\.linuxcnc\.du_max_V: must be above 0"):
        linuxcnc.options(m)


def _trapezoid_mm(dist_mm: float, v_mm_s: float, a_mm_s2: float, Ts: float) -> np.ndarray:
    """A move as LinuxCNC plans it: constant acceleration, no jerk limit (steps of a)."""
    t_a = v_mm_s / a_mm_s2
    t_c = dist_mm / v_mm_s - t_a
    t = np.arange(0.0, 2 * t_a + t_c + Ts, Ts)
    t_d = t - (t_a + t_c)
    return np.where(t < t_a, 0.5 * a_mm_s2 * t ** 2,
                    np.where(t < t_a + t_c, v_mm_s * (t - 0.5 * t_a),
                             dist_mm - 0.5 * a_mm_s2 * np.clip(t_a - t_d, 0.0, None) ** 2))


def test_lag_share_aims_the_stream_at_the_reference(tmp_path):
    # eq. (14) aims at P*, which lags R at each step of acceleration; lag_share 1 aims at R
    from postproc.drive.model import machine_models, simulate_axis

    n_pre, rest = 5, 200
    x = np.concatenate([np.zeros(rest), _trapezoid_mm(3.0, 20.0, 200.0, 1e-3), np.full(rest, 3.0)])
    n = len(x)
    gate = np.zeros(n_pre + n + 20, dtype=bool)
    gate[n_pre:n_pre + n] = True
    pos = np.zeros((len(gate), 3))
    pos[n_pre:n_pre + n, 0] = x
    pos[n_pre + n:, 0] = 3.0
    z = np.zeros(len(gate), np.int64)
    rec = Recording(position_mm=pos, bias=np.zeros_like(pos), line=z, gate=gate, depth=z,
                    underruns=z, sample_period_s=0.001, version="test")
    one = "G21 G90\nG1 F1200 X3\nM2\n"
    cref = lref.from_recording(rec, one, _segments(one), Path("p.ngc"))
    R = cref.reference.position_mm[:, 0]
    lag_um = 1e3 * np.abs(R - simulate_axis(machine_models(MACHINE)[0], R, friction=False)
                          .position_mm).max()
    err = {s: np.abs(lref.compensate_segments(cref, MACHINE, lag_share=s).error_comp_um[:, 0])
           .max() for s in (0.0, 1.0)}
    assert lag_um > 5.0                          # the loop's own lag at the steps
    assert err[0.0] > 0.7 * lag_um               # aimed at P*, the lag stays
    assert err[1.0] < 0.4 * err[0.0]             # aimed at R, u_c takes most of it out
    assert linuxcnc.options(MACHINE)["lag_share"] == 1.0
    from postproc.errors import MachineFileError

    for bad, msg in (("1.5", "must be at most 1"), ("-0.1", "must be at least 0"),
                     ("yes", "must be a finite number")):
        m = _machine_with(tmp_path, f"{{lag_share: {bad}}}")
        with pytest.raises(MachineFileError, match=rf"controller\.linuxcnc\.lag_share: {msg}"):
            linuxcnc.options(m)


@needs_linuxcnc
@pytest.mark.slow
def test_end_wait_plays_a_segment_that_outlasts_its_dwell_to_its_end(tmp_path, monkeypatch):
    # Task may end a segment's settle dwell early (under load, up to 9 ms was seen); here
    # the first segment's stream outlasts the dwell by 0.3 s, a dwell ended that much early.
    # Without digital_in the gate drops with those rows still in the FIFO and the next
    # segment plays them first; with it, M65 waits until the segment's end row is played.
    from postproc.linuxcnc.run import run_copy

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    prog = tmp_path / "two.ngc"
    prog.write_text(PROGRAM)
    extra = int(0.3 / MACHINE.sample_period_s)
    played = {}
    for din in (None, 5):
        m = MACHINE if din is None else _machine_with(tmp_path, f"{{digital_in: {din}}}")
        opts = linuxcnc.options(m)
        cref = lref.controller_reference(prog, m, opts, expected_s=5.0)
        lens = [b - a + (extra if i == 0 else 0) for i, (a, b) in enumerate(cref.segments)]
        uc = [np.outer(0.1 + np.arange(n) * 1e-4, [1.0, -1.0, 0.5]) * (i + 1)
              for i, n in enumerate(lens)]
        files = lref.copy_files(cref.source, cref.program_segments, "two", uc, opts,
                                "two.stream")
        rec = run_copy(lref.run_files(files, "two"), "two.linuxcnc.ngc", m, lref.num_dio(opts),
                       expected_s=5.0)
        rises = np.flatnonzero(np.diff(rec.gate.astype(np.int8)) == 1) + 1
        falls = np.flatnonzero(np.diff(rec.gate.astype(np.int8)) == -1) + 1
        assert len(rises) == len(falls) == 2
        # each segment's rows from the period after its rise, as the drive got them
        played[din] = (all(np.allclose(rec.bias[r + 1:r + 1 + len(u)], u, atol=1e-5)
                           for r, u in zip(rises, uc)), int(rec.depth[-1]),
                       int(falls[0] - rises[0]))
    ok, left, on = played[None]
    assert not ok and left > 0                  # the old behaviour: rows left behind
    ok, left, on = played[5]
    assert ok and left == 0                     # the wait: every row, in its own segment
    assert on >= lens[0] + 1                    # the gate stayed up to the end row
    assert on < lens[0] + 0.2 / MACHINE.sample_period_s     # and not much longer

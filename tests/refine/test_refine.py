"""refine: alignment of a run log, the learning update, its guard rail and the command.

A short part (tests/conftest.py SHORT_PART, ~2.5 s, X and Y reversals) on the strict
plant; the full parts and plants are measured by benchmarks/refine.py."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from postproc.cli import main
from postproc.config import load_plant
from postproc.drive.model import machine_models
from postproc.identify.log import IdentLog, LogFileError, read_run_log, write_log
from postproc.job import program_reference
from postproc.nmpfp.compensate import compensate
from postproc.refine.align import align_run, table_shift
from postproc.refine.learn import (CUTOFF_SHARE, LINEAR_REGULARISER, REST_WEIGHT,
                                   impulse_response_mm_per_V, learning_cutoff_Hz,
                                   learning_step, learning_weight, linear_response_mm,
                                   rate_limited, refine, zero_phase_lowpass)
from postproc.refine.virtual import run_table

ROOT = Path(__file__).resolve().parents[2]
STRICT = load_plant(ROOT / "machines" / "plants" / "lugre_strict.yaml")


@pytest.fixture(scope="module")
def job(mill, tmp_path_factory, short_part_text):
    """The short part's reference and its main-job table (piqp: the fast back end)."""
    p = tmp_path_factory.mktemp("part") / "part.nc"
    p.write_text(short_part_text)
    ref = program_reference(p, mill)
    return p, ref, compensate(ref, mill, solver="piqp").u_c_V


def test_log_is_found_by_its_commanded_path_and_the_table_shift_measured(mill, job):
    _, ref, table = job
    run = run_table(ref, mill, STRICT, table, shift_s=0.0013, seed=3, lead=137, tail=40)
    a = align_run(run.log, ref, table)
    assert a.start == 137
    moving = np.ptp(ref.position_mm, axis=0) > 0
    np.testing.assert_allclose(a.table_shift_s[moving], 0.0013, atol=1.5e-4)
    np.testing.assert_array_equal(a.meas_mm, run.log.meas_mm[137:137 + len(ref)])
    # the shift search on its own: a table played 2 ms early
    k = np.arange(2000.0)
    u = np.sin(k / 50.0) * (k > 300)
    tau, res = table_shift(np.interp(k + 2.0, k, u), u, 1e-3)
    assert tau == pytest.approx(-0.002, abs=1e-9) and res < 1e-9


def test_a_log_of_another_program_is_refused_naming_axis_time_and_values(mill, job):
    _, ref, table = job
    run = run_table(ref, mill, STRICT, table, seed=3, lead=50)
    other = dataclasses.replace(ref, position_mm=ref.position_mm * np.array([1.0, 1.02, 1.0]))
    with pytest.raises(LogFileError, match=r"virtual run: the commanded path is not the "
                                           r"program's: at t = [0-9.]+ s.* y_cmd_mm = "):
        align_run(run.log, other, table)
    short = IdentLog(*(getattr(run.log, f)[:100] for f in ("t_s", "cmd_mm", "meas_mm", "u_V")),
                     run.log.present, 1e-3, "short.csv", run.log.uc_V[:100])
    with pytest.raises(LogFileError, match=r"short.csv: 100 samples .* does not cover"):
        align_run(short, ref, table)


def test_a_log_of_another_table_is_refused(mill, job):
    _, ref, table = job
    run = run_table(ref, mill, STRICT, table, seed=3, lead=50)
    with pytest.raises(LogFileError, match=r"x_uc_V is not T.npz's: at t = .* the log applied "
                                           r".* V, the table has .* V there"):
        align_run(run.log, ref, 0.5 * table, table="T.npz")
    late = run_table(ref, mill, STRICT, table, shift_s=0.008, seed=3, lead=50)
    with pytest.raises(LogFileError, match="allowed ±5 ms"):
        align_run(late.log, ref, table)


def test_filter_is_zero_phase_and_its_cutoff_is_where_the_axis_stops_answering(mill):
    t = np.arange(4000) * 1e-3
    slow = np.sin(2 * np.pi * 2.0 * t)
    fast = np.sin(2 * np.pi * 300.0 * t)
    y = zero_phase_lowpass(slow + fast + 0.3, 50.0, 1e-3)
    inner = slice(500, 3500)
    np.testing.assert_allclose(y[inner], (slow + 0.3)[inner], atol=2e-3)   # no lag, no DC loss
    for m in machine_models(mill):
        fc = learning_cutoff_Hz(m)
        f = np.array([fc * 0.999, fc])
        z = np.exp(2j * np.pi * f * m.Ts_s)
        mag = [abs(np.linalg.solve(zz * np.eye(4) - m.A, m.D)[0]) for zz in z]
        peak = max(abs(np.linalg.solve(np.exp(2j * np.pi * ff * m.Ts_s) * np.eye(4) - m.A,
                                       m.D)[0]) for ff in np.geomspace(1, fc, 400))
        assert mag[1] < CUTOFF_SHARE * peak <= mag[0] * 1.01, (m.name, fc)
        assert 10.0 < fc < 500.0


def test_two_iterations_on_the_strict_plant_lower_every_moving_axis(mill, job):
    """The true error of the next run (not the logged one) goes down on every moving axis,
    with a new noise seed and timing jitter each run, and the predicted error is what the
    next run does to within a few µm."""
    _, ref, table = job
    moving = np.ptp(ref.position_mm, axis=0) > 0
    rng = np.random.default_rng(4)
    errors = []
    for it in range(3):
        run = run_table(ref, mill, STRICT, table, shift_s=float(rng.uniform(-2e-3, 2e-3)),
                        seed=10 + it, lead=int(rng.integers(20, 200)), tail=30)
        errors.append(np.abs(run.error_um).max(0))
        if it == 2:
            break
        res = refine(ref, mill, [align_run(run.log, ref, table)], table, solver="piqp")
        assert not res.kept[moving].any()
        pred = np.abs(res.predicted_um).max(0)
        table = res.compensation.u_c_V
        assert np.abs(np.diff(table, axis=0)).max() <= mill.nmpfp.du_max_V + 1e-9
    e = np.array(errors)
    assert np.all(e[1, moving] < e[0, moving]) and np.all(e[2, moving] < e[0, moving]), e
    assert np.all(np.abs(pred - e[2])[moving] < 5.0), (pred, e[2])


def test_guard_rail_keeps_the_table_of_an_axis_not_predicted_better_through_nmpfp(
        mill, job, monkeypatch):
    """Without long rests (Y) NMPFP learns: an optimiser result that would make Y worse
    (here: Y's table tripled) is not used on Y; X takes the new table."""
    import postproc.nmpfp.compensate as nc
    _, ref, table = job
    run = run_table(ref, mill, STRICT, table, seed=3, lead=50)
    real = nc.compensate

    def worse_on_y(*args, **kwargs):
        c = real(*args, **kwargs)
        u = c.u_c_V.copy()
        u[:, 1] *= 3.0
        return dataclasses.replace(c, u_c_V=u)
    monkeypatch.setattr(nc, "compensate", worse_on_y)
    res = refine(ref, mill, [align_run(run.log, ref, table)], table, solver="piqp")
    assert res.through_model.tolist() == [False, True, False]      # X rests while Y moves
    assert res.kept.tolist() == [False, True, False]
    np.testing.assert_array_equal(res.compensation.u_c_V[:, 1], table[:, 1])
    assert not np.array_equal(res.compensation.u_c_V[:, 0], table[:, 0])
    assert res.compensation.stats["kept_axes"] == ["Y"]
    with pytest.raises(ValueError, match="gain"):
        refine(ref, mill, [align_run(run.log, ref, table)], table, gain=1.5)


REST_PART = """(a rest between two moves: each axis has a long rest)
G21 G90 G94 G17
G64 P0.01
F1200
G1 X6 Y3
G4 P0.6
G1 X0 Y0
M2
"""


def _main_job(mill, folder, name: str, text: str):
    """A part's path, reference and main-job table (piqp, as the other refine tests)."""
    p = folder / name
    p.write_text(text)
    ref = program_reference(p, mill)
    return p, ref, compensate(ref, mill, solver="piqp").u_c_V


@pytest.fixture(scope="module")
def rest_job(mill, tmp_path_factory):
    """REST_PART's reference and its main-job table."""
    return _main_job(mill, tmp_path_factory.mktemp("rest"), "rest.nc", REST_PART)


def test_axes_with_long_rests_learn_by_the_linear_step_and_the_guard_keeps_a_worse_one(
        mill, rest_job, monkeypatch):
    """Axes with a long rest take the linear step, u_c + Π(Δu) (no optimiser run); a step
    that would make Y worse (here: Y's step reversed) is not used on Y, X takes its step."""
    import postproc.nmpfp.compensate as nc
    import postproc.refine.learn as rl
    _, ref, table = rest_job
    run = run_table(ref, mill, STRICT, table, seed=3, lead=50)
    aligned = align_run(run.log, ref, table)
    monkeypatch.setattr(nc, "compensate", None)            # must not be called
    res = refine(ref, mill, [aligned], table)
    assert res.through_model.tolist() == [False, False, False]
    assert not res.kept[:2].any()
    R = ref.position_mm
    for j in (0, 1):
        w = learning_weight(R[:, j])
        du = learning_step(machine_models(mill)[j], R[:, j] - aligned.meas_mm[:, j],
                           res.gain[j], 1e-3, res.cutoff_Hz[j], w)
        assert np.abs(du).max() > 1e-3
        np.testing.assert_allclose(res.compensation.u_c_V[:, j],
                                   rate_limited(table[:, j] + du, mill.nmpfp.du_max_V),
                                   atol=1e-12)
    assert np.abs(np.diff(res.compensation.u_c_V, axis=0)).max() <= mill.nmpfp.du_max_V + 1e-12
    real = rl.learning_step
    calls = []

    def reversed_on_y(*args, **kwargs):
        calls.append(None)
        du = real(*args, **kwargs)
        return -3.0 * du if len(calls) == 2 else du
    monkeypatch.setattr(rl, "learning_step", reversed_on_y)
    res = refine(ref, mill, [aligned], table)
    assert res.kept.tolist() == [False, True, False]
    np.testing.assert_array_equal(res.compensation.u_c_V[:, 1], table[:, 1])
    assert res.compensation.stats["kept_axes"] == ["Y"]


def test_two_iterations_lower_every_moving_axis_of_a_part_with_rests(mill, rest_job):
    """The true error of each next run goes down on every moving axis of a part with a
    long rest, with a new noise seed and timing jitter each run."""
    _, ref, table = rest_job
    rng = np.random.default_rng(6)
    errors = []
    for it in range(3):
        run = run_table(ref, mill, STRICT, table, shift_s=float(rng.uniform(-2e-3, 2e-3)),
                        seed=30 + it, lead=int(rng.integers(20, 200)), tail=30)
        errors.append(np.abs(run.error_um).max(0)[:2])
        if it == 2:
            break
        table = refine(ref, mill, [align_run(run.log, ref, table)], table).compensation.u_c_V
    e = np.array(errors)
    assert np.all(e[1] < e[0]) and np.all(e[2] < e[1]), e


def test_learning_step_is_the_regularised_least_squares_step_and_keeps_rests(mill):
    """On a short signal the CG step equals the dense solution of
    (W HᵀH W + λ I) x = W Hᵀ Q(e), Δu = γ W x; where W = 0 (a rest) u_c does not change."""
    m = machine_models(mill)[0]
    n = 600
    k = np.arange(n)
    R = np.where(k < 200, 0.0, np.where(k < 400, (k - 200) * 1e-3, 0.2))   # rest, ramp, rest
    e = 1e-3 * np.sin(k / 30.0) * (k > 150)
    w = learning_weight(R)
    assert w[0] == REST_WEIGHT and w[300] == 1.0 and w[-1] == REST_WEIGHT
    assert w[199] == REST_WEIGHT and w[200] == w[201] == 1.0      # the first move: 200 -> 201
    w[w < 1.0] = 0.0                                               # rests held
    cut = learning_cutoff_Hz(m)
    du = learning_step(m, e, 0.7, 1e-3, cut, w)
    h = impulse_response_mm_per_V(m)[:n]
    H = np.array([[h[i - j] if i >= j else 0.0 for j in range(n)] for i in range(n)])
    lam = LINEAR_REGULARISER * float(np.max(np.abs(np.fft.rfft(impulse_response_mm_per_V(m))))) ** 2
    W = np.diag(w)
    x = np.linalg.solve(W @ H.T @ H @ W + lam * np.eye(n),
                        W @ H.T @ zero_phase_lowpass(e, cut, 1e-3))
    np.testing.assert_allclose(du, 0.7 * W @ x, atol=1e-3 * np.abs(du).max())   # CG to rtol 1e-6
    assert np.all(du[w == 0.0] == 0.0) and np.abs(du[w == 1.0]).max() > 0.0
    # H as the loop's convolution: the same as simulating the friction-free loop
    np.testing.assert_allclose(H @ du, linear_response_mm(m, du), atol=1e-12)


def _shop(tmp_path, root, mill, job, shift_s=0.001):
    """Main job, a logged run of its table: the files a shop has."""
    prog = tmp_path / "part.nc"
    prog.write_text(job[0].read_text())
    machine = str(root / "machines" / "mill.yaml")
    assert main([str(prog), "--machine", machine, "--writers", "csv,npz", "--no-plot",
                 "--jobs", "1", "--quiet"]) == 0
    with np.load(tmp_path / "part.npz") as d:
        table = d["u_c_V"]
    run = run_table(job[1], mill, STRICT, table, shift_s=shift_s, seed=5, lead=80, tail=10)
    write_log(tmp_path / "run1.csv", run.log)
    return prog, machine, table


@pytest.mark.slow
def test_cli_refines_next_to_the_program_and_reports(tmp_path, root, mill, job, capsys):
    import shutil
    prog, machine, table = _shop(tmp_path, root, mill, job)
    shutil.copy(tmp_path / "part.npz", tmp_path / "main.npz")
    capsys.readouterr()
    assert main(["refine", str(prog), "--machine", machine, "--log",
                 str(tmp_path / "run1.csv"), "--writers", "csv,npz", "--no-plot",
                 "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "logged run (measured)" in out and "next run (predicted)" in out
    with np.load(tmp_path / "part.npz") as d:
        new = d["u_c_V"]
    assert not np.array_equal(new, table)
    import json
    rep = json.loads((tmp_path / "part.report.json").read_text())
    info = rep["solver"]["refine"]
    assert info["table"] == str(tmp_path / "part.npz") and info["log_start_rows"] == [80]
    assert info["table_shift_ms"][0]["X"] == pytest.approx(1.0, abs=0.15)
    assert rep["solver"]["reference"] == {"source": "postproc planner",
                                          "du_max_V": mill.nmpfp.du_max_V}
    assert info["through_model_axes"] == ["Y"] and set(info["gain"]) == {"X", "Y", "Z"}
    m = rep["methods"]
    for a in ("X", "Y"):
        assert (m["next run (predicted)"]["axes"][a]["max_tracking_error_um"]
                < m["logged run (measured)"]["axes"][a]["max_tracking_error_um"])
    # the measured guard's memory is written with the tables, and the next refine of them
    # finds it and compares the new log with it
    assert info["iteration"] == 1 and info["history"] is None
    assert {g["status"] for g in info["guard"]} == {"first"}
    with np.load(tmp_path / "part.refine.npz") as d:
        np.testing.assert_array_equal(d["table_u_c_V"], new)
        np.testing.assert_array_equal(d["anchor_u_c_V"], table)
    run = run_table(job[1], mill, STRICT, new, shift_s=-0.001, seed=6, lead=40, tail=10)
    write_log(tmp_path / "run2.csv", run.log)
    assert main(["refine", str(prog), "--machine", machine, "--log",
                 str(tmp_path / "run2.csv"), "--writers", "csv,npz", "--no-plot",
                 "--jobs", "1", "--quiet"]) == 0
    info = json.loads((tmp_path / "part.report.json").read_text())["solver"]["refine"]
    assert info["iteration"] == 2 and info["history"] == str(tmp_path / "part.refine.npz")
    assert all(g["best_before_max_um"] is not None for g in info["guard"])
    assert {g["status"] for g in info["guard"]} <= {"better", "worse"}
    # the history of another table, given explicitly: refused, nothing written
    capsys.readouterr()
    before = (tmp_path / "part.npz").stat().st_mtime_ns
    assert main(["refine", str(prog), "--machine", machine, "--log",
                 str(tmp_path / "run1.csv"), "--table", str(tmp_path / "main.npz"),
                 "--history", str(tmp_path / "part.refine.npz"), "--no-plot", "--jobs", "1",
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "part.refine.npz: refine history: the table it was written with is not" in err, err
    assert (tmp_path / "part.npz").stat().st_mtime_ns == before
    # found by default next to the program but of another table: said, and started over
    assert main(["refine", str(prog), "--machine", machine, "--log",
                 str(tmp_path / "run1.csv"), "--table", str(tmp_path / "main.npz"),
                 "--writers", "csv,npz", "--no-plot", "--jobs", "1"]) == 0
    err = capsys.readouterr().err
    assert "part.refine.npz is not the history of the table played" in err, err
    info = json.loads((tmp_path / "part.report.json").read_text())["solver"]["refine"]
    assert info["iteration"] == 1 and info["history"] is None


def test_cli_bad_logs_exit_2_and_write_nothing(tmp_path, root, mill, job, capsys):
    prog, machine, table = _shop(tmp_path, root, mill, job)
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    log = read_run_log(tmp_path / "run1.csv", 1e-3, 10.0)
    u = log.u_V.copy()
    u[500, 0] = 10.0
    write_log(tmp_path / "clipped.csv", dataclasses.replace(log, u_V=u))
    other = dataclasses.replace(log, cmd_mm=log.cmd_mm + np.array([0.0, 0.01, 0.0]))
    write_log(tmp_path / "other.csv", other)
    ident = dataclasses.replace(log, uc_V=None)
    write_log(tmp_path / "ident.csv", ident)
    cases = [("clipped.csv", r"clipped.csv:502: column x_u_V: 10 V is at the DAC limit"),
             ("other.csv", r"other.csv: the commanded path is not part.nc's: at t = 0.000 s"),
             ("ident.csv", r"ident.csv: no u_c columns")]
    for name, message in cases:
        capsys.readouterr()
        assert main(["refine", str(prog), "--machine", machine, "--log", str(tmp_path / name),
                     "--no-plot", "--jobs", "1"]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err
        import re
        assert re.search(message, err), err
    after = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir() if p.name in before}
    assert after == before
    capsys.readouterr()
    assert main(["refine", str(prog), "--machine", machine, "--log",
                 str(tmp_path / "run1.csv"), "--gain", "0", "--jobs", "1"]) == 2
    assert "--gain" in capsys.readouterr().err


def test_several_logs_are_averaged(mill, job):
    """Two runs of one table (other seeds, shifts, lead-ins): the measured error is their
    mean, each aligned on its own."""
    _, ref, table = job
    runs = [run_table(ref, mill, STRICT, table, shift_s=s, seed=k, lead=lead)
            for s, k, lead in ((-0.001, 21, 60), (0.0015, 22, 140))]
    aligned = [align_run(r.log, ref, table) for r in runs]
    assert [a.start for a in aligned] == [60, 140]
    res = refine(ref, mill, aligned, table, solver="piqp")
    R = ref.position_mm
    mean_meas = (aligned[0].meas_mm + aligned[1].meas_mm) / 2
    moving = np.ptp(R, axis=0) > 0
    np.testing.assert_allclose(res.measured_um[:, moving], ((R - mean_meas) * 1e3)[:, moving],
                               atol=1e-9)
    assert res.table_shift_s.shape == (2, 3)
    np.testing.assert_allclose(res.table_shift_s[:, 0], [-0.001, 0.0015], atol=1.5e-4)


def test_tables_for_the_stream_writer_take_its_own_du(tmp_path, root, mill):
    """controller.linuxcnc.du_max_V bounds the new tables when the linuxcnc writer's are
    written (as in the main job); otherwise, and without it, nmpfp.du_max_V does."""
    from postproc.commands.refine import tables_machine
    from postproc.config import load_machine
    text = (root / "machines" / "mill.yaml").read_text().replace(
        "\ncontroller:\n", "\ncontroller:\n  linuxcnc: {du_max_V: 0.011}\n")
    path = tmp_path / "mill_du.yaml"
    path.write_text(text)
    m = load_machine(path)
    assert tables_machine(m, ("linuxcnc", "npz")).nmpfp.du_max_V == 0.011
    assert tables_machine(m, ("csv", "npz")).nmpfp.du_max_V == mill.nmpfp.du_max_V
    assert tables_machine(mill, ("linuxcnc",)).nmpfp.du_max_V == mill.nmpfp.du_max_V


TWO_RESTS_PART = REST_PART.replace("G1 X0 Y0\n", "G1 X0 Y0\nG4 P0.6\nG1 X6 Y3\n")


@pytest.fixture(scope="module")
def two_rests_job(mill, tmp_path_factory):
    """TWO_RESTS_PART's reference and its main-job table."""
    return _main_job(mill, tmp_path_factory.mktemp("rests"), "rests.nc", TWO_RESTS_PART)


def test_guard_stretches_hold_a_stop_its_rest_and_the_next_start(mill, two_rests_job):
    """Cut once, in the motion between the two rests, where it is fastest (steady sliding)."""
    from postproc.refine.learn import guard_stretches
    R = two_rests_job[1].position_mm[:, 0]
    (s0, e0), (s1, e1) = guard_stretches(R, mill.nmpfp)
    assert s0 == 0 and e0 == s1 and e1 == R.shape[0]
    v = np.abs(np.diff(R))
    moving = np.flatnonzero(v > 0)
    gaps = np.flatnonzero(np.diff(moving) >= mill.nmpfp.rest_samples)
    assert gaps.size == 2
    lo, hi = moving[gaps[0] + 1], moving[gaps[1]]            # the motion between the rests
    assert lo < e0 < hi and v[e0] == pytest.approx(v[lo:hi].max())
    assert guard_stretches(np.zeros(500), mill.nmpfp) == [(0, 500)]


def test_measured_guard_backtracks_a_worse_stretch_and_learns_on_the_others(mill,
                                                                            two_rests_job):
    """The second refine gets a log whose X got worse on its first stretch (a bump added to
    the measured error there): that stretch goes half way back to the table of the better
    run and learns nothing, each further worse log halves again until the better table is
    held (the line search across runs); the other stretches learn from the log."""
    from postproc.refine.history import MIN_FRACTION
    from postproc.refine.learn import guard_stretches

    _, ref, table0 = two_rests_job
    R = ref.position_mm
    chunks = guard_stretches(R[:, 0], mill.nmpfp)
    assert len(chunks) == 2
    s, e = chunks[0]
    run = run_table(ref, mill, STRICT, table0, seed=3, lead=50)
    res = refine(ref, mill, [align_run(run.log, ref, table0)], table0)
    assert {st.status for st in res.stretches} == {"first"}
    h = res.history
    assert h.iteration == 1
    np.testing.assert_array_equal(h.anchor_u_c_V, table0)
    np.testing.assert_array_equal(h.table_u_c_V, res.compensation.u_c_V)
    first_max = np.abs(res.measured_um[s:e, 0]).max()
    assert h.anchor_max_um[s, 0] == pytest.approx(first_max)
    table = res.compensation.u_c_V
    fractions = []
    for it in range(5):
        run = run_table(ref, mill, STRICT, table, seed=4 + it, lead=50)
        a = align_run(run.log, ref, table)
        meas = a.meas_mm.copy()
        meas[s + (e - s) // 2, 0] -= 0.05                      # X 50 µm worse on stretch 0
        a = dataclasses.replace(a, meas_mm=meas)
        nxt = refine(ref, mill, [a], table, history=h)
        by = {(st.axis, st.start_s): st for st in nxt.stretches}
        x0 = by[("X", s * 1e-3)]
        assert x0.anchor_um == pytest.approx(first_max) and x0.measured_um > 40.0
        fractions.append(x0.fraction)
        inner = slice(s + 50, e - 50)
        ratio = x0.fraction / h.trial_fraction[s, 0] if x0.fraction > 0 else 0.0
        back = h.anchor_u_c_V[inner, 0] + ratio * (table[inner, 0] - h.anchor_u_c_V[inner, 0])
        np.testing.assert_allclose(nxt.compensation.u_c_V[inner, 0], back, atol=1e-9)
        if it == 0:
            # the others were not worse: they learn from this log (a new table there)
            assert all(st.status == "better" for k, st in by.items() if k != ("X", s * 1e-3))
            s1, e1 = chunks[1]
            assert np.abs(nxt.compensation.u_c_V[s1 + 50:e1 - 50, 0]
                          - table[s1 + 50:e1 - 50, 0]).max() > 1e-4
        assert nxt.history.iteration == it + 2
        h, table = nxt.history, nxt.compensation.u_c_V
    assert fractions == [0.5, 0.25, MIN_FRACTION, 0.0, 0.0], fractions
    assert x0.status == "held"
    np.testing.assert_allclose(table[s + 50:e - 50, 0], table0[s + 50:e - 50, 0], atol=1e-9)


def test_a_history_of_another_table_is_refused(mill, rest_job):
    _, ref, table = rest_job
    run = run_table(ref, mill, STRICT, table, seed=3, lead=50)
    a = align_run(run.log, ref, table)
    h = refine(ref, mill, [a], table).history
    with pytest.raises(ValueError, match=r"refine history: the table it was written with is "
                                         r"not the table played: axis X at sample \d+"):
        refine(ref, mill, [a], table, history=h)


def test_history_round_trip_and_bad_files(tmp_path):
    from postproc.errors import InputError
    from postproc.refine.history import History, history_producer, read_history
    rng = np.random.default_rng(1)
    a = {f: rng.normal(size=(50, 3)) for f in ("references_mm", "table_u_c_V", "anchor_u_c_V",
                                               "anchor_max_um", "trial_fraction")}
    a["anchor_max_um"][:, 2] = np.nan                       # an axis that does not move
    h = History(iteration=3, **a)
    (path,) = history_producer(h, "part")(tmp_path)
    assert path.name == "part.refine.npz"
    back = read_history(path)
    assert back.iteration == 3
    for f, v in a.items():
        np.testing.assert_array_equal(getattr(back, f), v)
    np.savez(tmp_path / "bad.npz", references_mm=a["references_mm"])
    with pytest.raises(InputError, match=r"bad.npz: --history: not a refine history \(no "
                                         r"array 'table_u_c_V'"):
        read_history(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="must all be"):
        History(iteration=1, **dict(a, trial_fraction=np.zeros((49, 3))))

"""Run logs for refine: the identify log format with u_c, and the refusals of read_run_log."""

import numpy as np
import pytest

from postproc.identify.log import (RUN_COLUMNS, IdentLog, LogFileError, read_log, read_run_log,
                                   write_log)


def run_log(n=200, seed=0, uc=True):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    cmd = np.column_stack([np.sin(t), np.cos(t), 0.1 * t])
    meas = cmd + rng.normal(0, 1e-4, (n, 3))
    u = rng.normal(0, 1.0, (n, 3))
    return IdentLog(t, cmd, meas, u, np.ones(3, dtype=bool), 1e-3, "run.csv",
                    uc_V=rng.normal(0, 0.5, (n, 3)) if uc else None)


def test_csv_round_trip_with_uc(tmp_path):
    log = run_log()
    p = tmp_path / "run.csv"
    write_log(p, log)
    assert p.read_text().splitlines()[0] == ",".join(RUN_COLUMNS)
    back = read_run_log(p, 1e-3, 10.0)
    np.testing.assert_allclose(back.uc_V, log.uc_V, atol=1e-6)
    np.testing.assert_allclose(back.u_V, log.u_V, atol=1e-6)
    np.testing.assert_allclose(back.meas_mm, log.meas_mm, atol=1e-7)
    # an identification log (no u_c) still reads as before, and has no uc_V
    write_log(p, run_log(uc=False))
    assert read_log(p, 1e-3).uc_V is None


@pytest.mark.parametrize("tagged", [False, True])
def test_halsampler_with_uc(tmp_path, tagged):
    log = run_log(50)
    v = np.stack([log.cmd_mm, log.meas_mm, log.u_V, log.uc_V], axis=2).reshape(50, 12)
    rows = [" ".join(f"{x:.7f}" for x in r) for r in v]
    if tagged:
        rows = [f"{k + 100} {r}" for k, r in enumerate(rows)]
    p = tmp_path / "run.log"
    p.write_text("\n".join(rows) + "\n")
    back = read_run_log(p, 1e-3, 10.0)
    np.testing.assert_allclose(back.uc_V, log.uc_V, atol=1e-7)
    np.testing.assert_allclose(back.cmd_mm, log.cmd_mm, atol=1e-7)
    np.testing.assert_allclose(back.t_s, np.arange(50) * 1e-3)


def test_uc_on_some_axes_only_is_refused(tmp_path):
    p = tmp_path / "run.csv"
    write_log(p, run_log())
    lines = p.read_text().splitlines()
    header = lines[0].split(",")
    drop = header.index("y_uc_V")
    p.write_text("\n".join(",".join(f for i, f in enumerate(ln.split(",")) if i != drop)
                           for ln in lines) + "\n")
    with pytest.raises(LogFileError, match=r"run.csv:1: .*y_uc_V is missing"):
        read_log(p, 1e-3)


def test_identification_log_is_refused_for_refine(tmp_path):
    p = tmp_path / "ident.csv"
    write_log(p, run_log(uc=False))
    with pytest.raises(LogFileError, match=r"ident.csv: no u_c columns \(x_uc_V,y_uc_V,z_uc_V\)"):
        read_run_log(p, 1e-3, 10.0)


@pytest.mark.parametrize("fmt", ["csv", "halsampler"])
def test_clipped_drive_is_refused_naming_line_column_value(tmp_path, fmt):
    log = run_log()
    u = log.u_V.copy()
    u[57, 1] = -10.0
    log = IdentLog(log.t_s, log.cmd_mm, log.meas_mm, u, log.present, 1e-3, "", log.uc_V)
    p = tmp_path / "run.csv"
    if fmt == "csv":
        write_log(p, log)
        line = 59                      # header, then row 0 on line 2
    else:
        v = np.stack([log.cmd_mm, log.meas_mm, log.u_V, log.uc_V], axis=2).reshape(-1, 12)
        p.write_text("\n" + "\n".join(" ".join(f"{x:.7f}" for x in r) for r in v) + "\n")
        line = 59                      # a blank first line, then row 0 on line 2
    with pytest.raises(LogFileError, match=rf"run.csv:{line}: column y_u_V: -10 V is at the DAC "
                                           rf"limit ±10 V \(1 samples\)"):
        read_run_log(p, 1e-3, 10.0)
    assert len(read_run_log(p, 1e-3, 12.0)) == 200      # a larger limit: not clipped


def test_wrong_period_and_lost_samples_are_refused(tmp_path):
    p = tmp_path / "run.csv"
    write_log(p, run_log())
    with pytest.raises(LogFileError, match="not by the machine's sample_period_s = 0.002"):
        read_run_log(p, 2e-3, 10.0)
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:40] + lines[42:]) + "\n")
    with pytest.raises(LogFileError, match=r"run.csv:41: column t_s: .*lost samples"):
        read_run_log(p, 1e-3, 10.0)

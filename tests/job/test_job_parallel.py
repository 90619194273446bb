"""The main job's outputs are the same bytes for every --jobs N (issue 17)."""

import json

from postproc.cli import main

#: Dwells long enough to cut every axis into chunks of different lengths, so that the pool
#: solves them out of order (the longest first).
PART = """(chunks of several lengths)
G21 G90 G94 G17
G64 P0.01
F1200
G1 X8 Y3 Z-1
G4 P0.5
G1 X2 Y6
G1 X9
G4 P0.5
G1 X0 Y0 Z0
M2
"""


def test_outputs_are_byte_identical_for_jobs_1_2_3(tmp_path, root, capsys):
    prog = tmp_path / "p.nc"
    prog.write_text(PART)
    tables = {}
    for jobs in (1, 2, 3):
        out = tmp_path / f"jobs{jobs}"
        code = main([str(prog), "--machine", str(root / "machines" / "mill.yaml"), "-o",
                     str(out), "--jobs", str(jobs), "--no-plot", "--quiet"])
        assert code == 0, capsys.readouterr().err
        tables[jobs] = {name: (out / name).read_bytes() for name in ("p.uc.csv", "p.npz")}
    assert tables[1] == tables[2] == tables[3]
    # the part is what the test needs: every axis in more than one chunk
    stats = json.loads((tmp_path / "jobs1" / "p.report.json").read_text())["solver"]["axes"]
    assert all(a["chunks"] >= 2 for a in stats.values()), stats


def test_a_long_program_makes_its_report_after_the_spread_with_the_same_outputs(
        tmp_path, root, capsys, monkeypatch):
    """Above REPORT_BESIDE_SPREAD_MAX_SAMPLES the report waits for the spread (a lower memory
    peak); the files are the same as when it is made beside it."""
    import postproc.commands.run as run
    import postproc.evaluate.report as report_mod
    import postproc.evaluate.spread as spread_mod

    prog = tmp_path / "p.nc"
    prog.write_text(PART)
    order = []
    real_report, real_finish = report_mod.job_report, spread_mod.finish_spread

    def job_report(*a, **k):
        order.append("report")
        return real_report(*a, **k)

    def finish_spread(*a, **k):
        order.append("spread")
        return real_finish(*a, **k)

    monkeypatch.setattr(report_mod, "job_report", job_report)
    monkeypatch.setattr(spread_mod, "finish_spread", finish_spread)
    outs = {}
    for limit in (10 ** 9, 0):
        monkeypatch.setattr(run, "REPORT_BESIDE_SPREAD_MAX_SAMPLES", limit)
        out = tmp_path / f"limit{limit}"
        code = main([str(prog), "--machine", str(root / "machines" / "mill.yaml"), "-o",
                     str(out), "--jobs", "2", "--no-plot", "--quiet"])
        assert code == 0, capsys.readouterr().err
        rep = json.loads((out / "p.report.json").read_text())
        rep.pop("compute_time_s"), rep["solver"].pop("wall_time_s"), rep["solver"].pop(
            "real_time_factor")
        for a in rep["solver"]["axes"].values():
            for k in [k for k in a if "time" in k or "latency" in k]:
                a.pop(k)
        outs[limit] = ({n: (out / n).read_bytes() for n in ("p.uc.csv", "p.npz")}, rep)
    assert order == ["report", "spread", "spread", "report"]
    assert outs[10 ** 9] == outs[0]

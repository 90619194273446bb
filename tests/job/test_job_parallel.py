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

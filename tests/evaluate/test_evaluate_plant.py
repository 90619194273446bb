"""`postproc evaluate` with plants, baselines, sweeps, and the Markdown/PNG report."""

import json

import numpy as np
import pytest
import yaml

from postproc.canon import Reference
from postproc.cli import main
from postproc.reference_io import write_reference_csv

TS = 0.001


@pytest.fixture()
def reversal_csv(tmp_path):
    n = 1200
    t = np.arange(n) * TS
    s = 2.0 * (1.0 - np.cos(2 * np.pi * t))
    ref = Reference(t_s=t, position_mm=np.column_stack([s, -s, 0.5 * s]),
                    line=np.zeros(n, dtype=np.int64), sample_period_s=TS)
    p = tmp_path / "rev.csv"
    write_reference_csv(p, ref)
    return p


def test_lugre_plant_report_with_baselines_and_sweep(root, tmp_path, reversal_csv, capsys):
    out = tmp_path / "out"
    out.mkdir()
    args = ["evaluate", str(reversal_csv), "--machine", str(root / "machines" / "mill.yaml"),
            "--plant", str(root / "machines" / "plants" / "lugre_strict.yaml"),
            "--methods", "none,coulomb,tefc,lfc", "--sweep", "friction=0.9,1.1", "-o", str(out)]
    assert main(args) == 0
    report = json.loads((out / "rev.report.json").read_text())
    assert report["plant"] == "lugre_strict"
    desc = report["plant_description"]
    assert desc["axes"]["X"]["friction_model"] == "lugre" and desc["substeps"] == 10
    assert desc["axes"]["Z"]["lugre"]["sigma0_V_per_rad"] == 1300.0
    m = report["methods"]
    assert list(m) == ["none", "coulomb", "tefc", "lfc"]
    assert m["tefc"]["kind"] == "online" and m["coulomb"]["kind"] == "feedforward"
    for name in ("coulomb", "tefc", "lfc"):
        for a in "XYZ":
            assert (m[name]["axes"][a]["max_tracking_error_um"]
                    < m["none"]["axes"][a]["max_tracking_error_um"])
    sw = report["sweeps"]["friction"]
    assert list(sw) == ["0.9", "1.1"]
    # the plant does not change with what the methods believe: none is the same run
    assert sw["0.9"]["methods"]["none"] == {k: v for k, v in m["none"].items()}
    assert (sw["0.9"]["methods"]["coulomb"]["axes"]["X"]
            != sw["1.1"]["methods"]["coulomb"]["axes"]["X"])
    md = (out / "rev.report.md").read_text()
    assert "| P-PI + TEFC |" in md and "friction levels × 0.9" in md and "lugre σ0=400" in md
    for fig in ("tracking", "compensation", "contour", "path", "sweep-friction"):
        assert (out / f"rev.{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]     # no temp files left
    assert "lugre_strict" in capsys.readouterr().out
    # deterministic: the same command gives the same report
    first = (out / "rev.report.json").read_text()
    assert main(args + ["--no-figures"]) == 0
    assert (out / "rev.report.json").read_text() == first


def test_sweeps_scale_what_the_methods_believe(mill):
    from postproc.evaluate.methods import believed_machine
    b = believed_machine(mill, "inertia", 1.1)
    f = believed_machine(mill, "friction", 0.9)
    for j, a in enumerate(mill.axes):
        assert b.axes[j].servo.J_kg_m2 == pytest.approx(1.1 * a.servo.J_kg_m2)
        assert b.axes[j].servo.B_kg_m2_per_s == pytest.approx(1.1 * a.servo.B_kg_m2_per_s)
        assert b.axes[j].friction == a.friction
        assert f.axes[j].friction.ds_neg_V == pytest.approx(0.9 * a.friction.ds_neg_V)
        assert f.axes[j].servo == a.servo and f.axes[j].controller == a.controller


def test_machine_file_plant_section_is_used(root, tmp_path, reversal_csv):
    raw = yaml.safe_load((root / "machines" / "mill.yaml").read_text())
    raw["plant"] = {"name": "from-machine", "axes": {"X": {"inertia_scale": 1.1}}}
    mfile = tmp_path / "m.yaml"
    mfile.write_text(yaml.safe_dump(raw))
    assert main(["evaluate", str(reversal_csv), "--machine", str(mfile), "--no-figures",
                 "-o", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "rev.report.json").read_text())
    assert report["plant"] == "from-machine"
    assert report["plant_description"]["axes"]["X"]["inertia_scale"] == 1.1


@pytest.mark.parametrize("extra,match", [
    (["--sweep", "stiffness=0.9"], "NAME one of friction, inertia"),
    (["--sweep", "friction=a,b"], "must be numbers"),
    (["--sweep", "inertia=-1"], "between 0 and 10"),
    (["--methods", "none,magic"], "magic"),
])
def test_bad_options_exit_2_without_files(root, tmp_path, reversal_csv, capsys, extra, match):
    out = tmp_path / "out"
    out.mkdir()
    code = main(["evaluate", str(reversal_csv), "--machine", str(root / "machines" / "mill.yaml"),
                 "-o", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2 and match in err and "Traceback" not in err
    assert not list(out.iterdir())


def test_bad_plant_file_exit_2_names_key_and_value(root, tmp_path, reversal_csv, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  axes:\n    Y:\n      noise_std_mm: -1\n")
    out = tmp_path / "out"
    out.mkdir()
    code = main(["evaluate", str(reversal_csv), "--machine", str(root / "machines" / "mill.yaml"),
                 "--plant", str(bad), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "bad.yaml" in err and "plant.axes.Y.noise_std_mm" in err
    assert "-1" in err and "Traceback" not in err
    assert not list(out.iterdir())


@pytest.fixture(scope="module")
def strict_circle(root, tmp_path_factory):
    """The circle on the strict LuGre plant with every method (one run for the tests below)."""
    out = tmp_path_factory.mktemp("strict")
    code = main(["evaluate", str(root / "samples" / "circle3d_ref.csv"),
                 "--machine", str(root / "machines" / "mill.yaml"),
                 "--plant", str(root / "machines" / "plants" / "lugre_strict.yaml"),
                 "--methods", "none,coulomb,tefc,lfc,nmpfp", "--no-figures", "-o", str(out)])
    assert code == 0
    return json.loads((out / "circle3d_ref.report.json").read_text())["methods"]


def test_nmpfp_row_on_the_strict_plant(strict_circle):
    """The issue's acceptance on the circle: NMPFP −60 % per axis, −50 % contour."""
    m = strict_circle
    for a in "XYZ":
        e = m["nmpfp"]["axes"][a]["max_tracking_error_um"]
        assert e <= 0.4 * m["none"]["axes"][a]["max_tracking_error_um"], a
    assert m["nmpfp"]["contour"]["max_um"] <= 0.5 * m["none"]["contour"]["max_um"]


@pytest.mark.xfail(strict=True, reason="known gap (issues 6, 14): on the strict plant lfc and "
                   "tefc still beat NMPFP on some axes of the circle; the residual is the "
                   "pre-sliding NMPFP's rigid stick does not model (figures: "
                   "benchmarks/robustness.py and the issue notes)")
def test_nmpfp_beats_every_baseline_on_the_strict_plant(strict_circle):
    m = strict_circle
    for a in "XYZ":
        e = m["nmpfp"]["axes"][a]["max_tracking_error_um"]
        for b in ("coulomb", "tefc", "lfc"):
            assert e < m[b]["axes"][a]["max_tracking_error_um"], (a, b)

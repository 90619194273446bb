"""The main job's report from a Compensation (independent of the optimiser), and its one formatter."""

import json

import numpy as np
import pytest

from postproc.canon import Compensation
from postproc.evaluate.figures import plot_report
from postproc.evaluate.format import format_report
from postproc.evaluate.report import job_report, reduction_pct
from postproc.outputs import json_text
from postproc.reference_io import read_reference_csv


def _comp(root):
    ref = read_reference_csv(root / "samples" / "circle3d_ref.csv", 0.001)
    n = len(ref)
    e0 = np.zeros((n, 3)); e0[100] = [10.0, -20.0, 30.0]
    e1 = e0 / 4
    uc = np.zeros((n, 3)); uc[200:, 1] = 0.5
    return Compensation(reference=ref, u_c_V=uc, error_none_um=e0, error_comp_um=e1,
                        stats={"windows": 3})


def test_report_numbers_follow_the_arrays(root, mill, tmp_path):
    comp = _comp(root)
    rep = job_report(comp, mill, root / "samples" / "circle3d.nc")
    d = json.loads(json_text(rep.to_dict()))                 # strict JSON
    assert list(d) == ["input", "machine", "plant", "duration_s", "samples", "methods",
                       "compensation", "solver"]
    assert set(d["methods"]["none"]) == {"axes", "contour"}  # the main job: no kind/stats
    assert d["methods"]["none"]["axes"]["Y"]["max_tracking_error_um"] == 20.0
    assert d["methods"]["nmpfp"]["axes"]["Z"]["max_tracking_error_um"] == 7.5
    assert d["compensation"]["Y"]["max_abs_du_c_V"] == 0.5
    assert d["solver"] == {"windows": 3}
    # contour: the only displaced sample is off the path by |(10,-20,30)| µm at most
    assert 0 < d["methods"]["none"]["contour"]["max_um"] <= np.linalg.norm([10, 20, 30]) + 1e-9
    plot_report(comp, tmp_path / "r.png")
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    assert reduction_pct(0.0, 1.0) == 0.0 and reduction_pct(4.0, 1.0) == 75.0


def test_one_formatter_renders_markdown_and_text_from_the_same_numbers(root, mill):
    rep = job_report(_comp(root), mill, root / "samples" / "circle3d.nc")
    md = format_report(rep, "markdown")
    text = format_report(rep, "text")
    for out in (md, text):
        assert "P-PI + NMPFP: max tracking error reduced by X 75.0 %, Y 75.0 %, Z 75.0 %" in out
        assert "20.0" in out and "7.5" in out
    assert md.startswith("# circle3d.nc on mill, nominal plant")
    assert "| P-PI + NMPFP | " in md and "|---|" in md
    assert "|" not in text
    assert "compute time" not in text
    from dataclasses import replace
    assert "compute time 12.3 s" in format_report(replace(rep, compute_time_s={"total": 12.3}),
                                                  "text")
    with pytest.raises(ValueError, match="style"):
        format_report(rep, "html")


def test_json_has_no_nan_and_no_numpy_types():
    text = json_text({"a": np.float64(0.5), "b": float("nan"), "c": [np.inf, -np.inf, 1],
                      "d": np.arange(2), "e": {"f": np.int64(3)}})
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": 0.5, "b": None, "c": [None, None, 1], "d": [0, 1],
                                "e": {"f": 3}}


# --- the spread over plausible machines (issue 14) -------------------------------------------

def _golden_comp(root, mill, stem="circle3d"):
    from postproc.canon import Reference
    with np.load(root / "tests" / "golden" / f"{stem}.npz") as z:
        ref = Reference(t_s=z["t_s"], position_mm=z["references_mm"], line=z["line"],
                        sample_period_s=mill.sample_period_s)
        return Compensation(reference=ref, u_c_V=z["u_c_V"], error_none_um=z["error_none_um"],
                            error_comp_um=z["error_comp_um"])


@pytest.fixture(scope="module")
def circle_spread(root, mill):
    from postproc.evaluate.spread import machine_spread
    comp = _golden_comp(root, mill)
    return comp, machine_spread(comp, mill)


def test_spread_plants_are_the_documented_corners_and_presliding_levels(root, mill):
    from postproc.config import load_plant
    from postproc.evaluate.spread import spread_plants
    plants = spread_plants(mill)
    assert plants == spread_plants(mill)                     # fixed, deterministic
    corners = [tuple((a.inertia_scale, a.damping_scale, a.friction_scale) for a in p.axes)
               for p in plants if p.axes[0].friction_model == "stribeck"]
    assert len(corners) == 4 and all(len(set(c)) == 1 for c in corners)
    signs = [tuple(np.sign(np.array(c[0]) - 1)) for c in corners]
    assert all(np.prod(s) == 1 for s in signs) and len(set(signs)) == 4
    for p in plants:                                          # exact sensors
        assert p.velocity_feedback == "exact" and p.seed == 0
        assert all(a.noise_std_mm == 0 and a.encoder_resolution_mm == 0 and a.dac_bits == 0
                   for a in p.axes)
    # the 0.5 µm scenario's bristles are those of the plant file of the same travel
    # (its J, B, friction errors and sensors aside; the file rounds |d_s| and r_g to 2-3
    # digits, and its σ1 carries lugre_strict.yaml's one-digit σ1 = 0.7)
    file = load_plant(root / "machines" / "plants" / "lugre_presliding_0p5um.yaml", mill)
    mine = [p for p in plants if p.name == "pre-sliding 0.5 µm"][0]
    for a, b in zip(mine.axes, file.axes):
        assert a.friction_model == "lugre"
        assert a.lugre.sigma0_V_per_rad == pytest.approx(b.lugre.sigma0_V_per_rad, rel=1e-2)
        assert a.lugre.sigma1_V_s_per_rad == pytest.approx(b.lugre.sigma1_V_s_per_rad, rel=3e-2)


def test_a_spread_scenario_equals_a_direct_simulation(root, mill, circle_spread):
    from postproc.evaluate.spread import spread_plants
    from postproc.plant.simulator import simulate
    comp, spread = circle_spread
    plants = spread_plants(mill)
    assert [s.name for s in spread.scenarios] == [p.name for p in plants]
    for k in (1, len(plants) - 1):                           # a corner and a LuGre plant
        with_uc = simulate(comp.reference, mill, plants[k], comp.u_c_V)
        none = simulate(comp.reference, mill, plants[k])
        for j, a in enumerate("XYZ"):
            assert spread.scenarios[k].nmpfp_um[a] == np.max(np.abs(with_uc.error_um[:, j]))
            assert spread.scenarios[k].none_um[a] == np.max(np.abs(none.error_um[:, j]))


def test_spread_on_a_process_pool_equals_the_spread_in_process(root, mill, circle_spread):
    """The job's executor runs the spread's simulations; the result does not depend on it."""
    import concurrent.futures as cf

    from postproc.evaluate.spread import machine_spread
    comp, spread = circle_spread
    with cf.ProcessPoolExecutor(max_workers=2) as ex:
        assert machine_spread(comp, mill, ex) == spread


def test_spread_worst_case_is_at_least_the_nominal_prediction(circle_spread):
    comp, spread = circle_spread
    for j, a in enumerate("XYZ"):
        nominal = float(np.max(np.abs(comp.error_comp_um[:, j])))
        assert spread.nominal_um[a] == nominal
        worst, name = spread.worst(a, "nmpfp")
        assert worst >= nominal
        assert worst == max(s.nmpfp_um[a] for s in spread.scenarios)
        assert name in [s.name for s in spread.scenarios]
        # and u_c still helps on the worst machine without it
        assert worst < spread.worst(a, "none")[0]


def _spread(nominal_X_um, worst_X_um):
    from postproc.evaluate.report import Spread, SpreadScenario
    return Spread(nominal_um={"X": nominal_X_um, "Y": 2.0, "Z": 2.0},
                  scenarios=(SpreadScenario("a", {"X": 50.0, "Y": 40.0, "Z": 30.0},
                                            {"X": worst_X_um, "Y": 3.0, "Z": 1.0}),
                             SpreadScenario("b", {"X": 60.0, "Y": 30.0, "Z": 20.0},
                                            {"X": 1.0, "Y": 3.5, "Z": 4.5})))


def test_report_json_has_a_strict_spread_section(root, mill):
    rep = job_report(_comp(root), mill, root / "samples" / "circle3d.nc",
                     _spread(8.0, 40.0))
    d = json.loads(json_text(rep.to_dict()), parse_constant=lambda c: pytest.fail(c))
    assert list(d)[-1] == "spread"
    x = d["spread"]["axes"]["X"]
    assert x == {"nominal_nmpfp_max_um": 8.0, "worst_nmpfp_max_um": 40.0,
                 "worst_nmpfp_scenario": "a", "worst_none_max_um": 60.0,
                 "worst_none_scenario": "b", "worst_over_nominal": 5.0,
                 "exceeds_2x_nominal": True}
    assert d["spread"]["axes"]["Y"]["exceeds_2x_nominal"] is False       # 3.5 ≤ 2 × 2
    assert d["spread"]["axes"]["Z"]["worst_nmpfp_scenario"] == "b"
    assert d["spread"]["scenarios"]["b"]["none_max_um"]["Y"] == 30.0
    zero = job_report(_comp(root), mill, root / "samples" / "circle3d.nc", _spread(0.0, 1.0))
    assert json.loads(json_text(zero.to_dict()))["spread"]["axes"]["X"]["worst_over_nominal"] \
        is None


def test_markdown_and_text_show_the_spread_and_warn_beyond_twice_the_nominal(root, mill):
    rep = job_report(_comp(root), mill, root / "samples" / "circle3d.nc",
                     _spread(8.0, 40.0))
    md, text = format_report(rep, "markdown"), format_report(rep, "text")
    assert "## Spread over plausible machines" in md
    assert "| X | 8.0 | 40.0 | a | 60.0 | b |" in md
    for out in (md, text):
        assert ("on axis X the machine may show up to 40.0 µm (a), more than 2× the nominal "
                "prediction of 8.0 µm") in out
        assert "on axis Z the machine may show up to 4.5 µm" in out        # 4.5 > 2 × 2
        assert "on axis Y" not in out
    assert "|" not in text and "-- Predicted max tracking error" in text
    calm = format_report(job_report(_comp(root), mill, root / "samples" / "circle3d.nc",
                                    _spread(30.0, 40.0)), "markdown")
    assert "on axis X" not in calm and "Spread over plausible machines" in calm
    assert "Spread" not in format_report(job_report(_comp(root), mill,
                                                    root / "samples" / "circle3d.nc"), "text")


def test_a_warm_pool_draws_the_figure_a_cold_one_leaves_it_here(root, tmp_path):
    import concurrent.futures as cf

    import matplotlib.pyplot  # noqa: F401  (what makes a pool warm)

    from postproc.commands.run import figure_in_worker
    from postproc.parallel import LocalPool

    comp = _comp(root)
    plot_report(comp, tmp_path / "here.png")
    with LocalPool(1) as pool:
        assert pool.plots_loaded
        png = figure_in_worker(comp, pool)
        assert png is not None and png.result() == (tmp_path / "here.png").read_bytes()
    with cf.ThreadPoolExecutor(1) as other:     # not a local pool: drawn in this process
        assert figure_in_worker(comp, other) is None
    assert figure_in_worker(comp, None) is None

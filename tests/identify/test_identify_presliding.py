"""The reversal test at rest (pre-sliding): the plan's passes, the fit on known data, and
the fit from a virtual-CNC run of LuGre plants with the strict plant's 0.1 µm noisy encoder."""

import dataclasses
import sys

import numpy as np
import pytest

from postproc.config import load_plant
from postproc.identify.fit import FitSettings, fit_presliding, reversal_swings
from postproc.identify.log import IdentLog
from postproc.identify.output import identified_data
from postproc.identify.plan import REVERSAL, PlanSettings, make_plan, plan_reference
from postproc.plant.simulator import simulate


def test_plan_holds_a_reversal_test_per_axis_back_at_the_start(mill):
    s = PlanSettings()
    plan = make_plan(mill, s)
    for j in range(3):
        rev = [p for p in plan.passes if p.axis == j and p.kind == REVERSAL]
        assert len(rev) == 5 * len(s.reversal_um)
        c = plan.start_mm[j]
        for i, a in enumerate(s.reversal_um):
            ends = [p.end_mm for p in rev[5 * i:5 * i + 5]]
            np.testing.assert_allclose(ends, c + 1e-3 * a * np.array([1, -1, 1, -1, 0]),
                                       atol=1e-12)
        assert all(p.dwell_s == s.reversal_dwell_s for p in rev)
        # it follows the axis' other passes, which end at the start too
        assert rev[0].start_mm == c
    assert not [p for p in make_plan(mill, PlanSettings(reversal_um=())).passes
                if p.kind == REVERSAL]


def _synthetic_log(k_V_per_mm, drift_um_per_dwell, amps_um, n_dwell=1000):
    """A still axis stepping ±a: meas follows cmd, u = k·(meas − 0) plus a linear creep."""
    levels = [0.0]
    for a in amps_um:
        levels += [a, -a, a, -a, 0.0]
    cmd = np.repeat(np.array(levels) * 1e-3, n_dwell)
    drift = np.repeat(np.arange(len(levels)) * drift_um_per_dwell * 1e-3, n_dwell)
    meas = cmd + drift
    u = k_V_per_mm * cmd
    X = np.zeros((len(cmd), 3))
    X[:, 1] = cmd
    M = np.zeros_like(X)
    M[:, 1] = meas
    U = np.zeros_like(X)
    U[:, 1] = u
    return IdentLog(np.arange(len(cmd)) * 1e-3, X, M, U, np.ones(3, dtype=bool), 1e-3, "syn")


def test_swings_cancel_a_linear_drift_and_give_the_stiffness():
    log = _synthetic_log(200.0, 0.05, (0.2, 0.8, 3.2))
    sw = reversal_swings(log, 1)
    assert [round(a, 6) for a, _, _ in sw] == [0.2, 0.8, 3.2]
    for a, dp, du in sw:
        assert dp == pytest.approx(2 * a, rel=1e-9)          # the drift cancels
        assert du == pytest.approx(200.0 * 2 * a * 1e-3, rel=1e-9)
    travel, n = fit_presliding(sw, 0.8)
    # the 3.2 µm swing (1.28 V) is past the static level: not pre-sliding
    assert n == 2 and travel == pytest.approx(0.8 / 200.0 * 1e3)      # 4 µm
    assert reversal_swings(log, 0) == []                     # X stands still: no reversal


def test_fit_keeps_pre_sliding_swings_and_calls_an_unmoved_table_rigid():
    s = FitSettings()
    # the 3.2 µm swing broke away (ΔU above the static level): not pre-sliding
    sw = [(0.2, 0.4, 0.08), (0.4, 0.8, 0.16), (3.2, 30.0, 0.9)]
    assert fit_presliding(sw, 0.8, s) == (pytest.approx(4.0), 2)
    rigid = [(0.2, 0.0, 0.1), (0.4, 0.1, 0.2), (0.8, -0.05, 0.4)]
    assert fit_presliding(rigid, 0.8, s) == (0.0, 0)


def _reversal_run(mill, plant_name, axes, root):
    plan = make_plan(mill, axes=axes)
    plan = dataclasses.replace(plan, passes=tuple(p for p in plan.passes if p.kind == REVERSAL))
    ref = plan_reference(plan)
    plant = load_plant(root / "machines" / "plants" / f"{plant_name}.yaml", mill)
    r = simulate(ref, mill, plant)
    log = IdentLog(ref.t_s, ref.position_mm.copy(), r.measured_mm, r.u_a_V,
                   np.ones(3, dtype=bool), mill.sample_period_s, plant_name)
    return plant, log


#: What the virtual CNC's LuGre plants show at rest under their own servo's dither (0.1 µm
#: rms encoder noise through the P-PI loop): the bristles relax (LuGre's drift), so the
#: table follows a held signal further than σ0 alone gives; the stated tolerance of the
#: fitted travel is this range of multiples of σ0's d̄_s/σ0·r_g.
LUGRE_FIT_RANGE = (0.8, 3.5)


@pytest.mark.parametrize("plant_name", ["lugre_presliding_8um", "lugre_strict"])
def test_fit_from_a_virtual_cnc_run_of_a_lugre_plant(mill, root, plant_name):
    sys.path.insert(0, str(root / "benchmarks"))
    from robustness import plant_presliding_um

    plant, log = _reversal_run(mill, plant_name, ("X", "Y"), root)
    true = plant_presliding_um(plant, mill)
    for j in (0, 1):
        f = mill.axes[j].friction
        ds = 0.5 * (f.ds_pos_V - f.ds_neg_V) * plant.axes[j].friction_scale
        travel, n = fit_presliding(reversal_swings(log, j), ds)
        assert n >= 3
        lo, hi = LUGRE_FIT_RANGE
        assert lo * true[j] <= travel <= hi * true[j], (plant_name, j, travel, true[j])


def test_fit_from_a_virtual_cnc_run_of_a_rigid_plant_is_zero(mill, root):
    plant, log = _reversal_run(mill, "backlash_cutting", ("X",), root)
    f = mill.axes[0].friction
    sw = reversal_swings(log, 0)
    assert len(sw) == len(PlanSettings().reversal_um)
    assert fit_presliding(sw, 0.5 * (f.ds_pos_V - f.ds_neg_V)) == (0.0, 0)


def test_identified_file_carries_the_travel_on_request_and_with_a_reversal_test(mill):
    from postproc.identify.fit import Identification

    class _A:          # the fields identified_data reads
        def __init__(self, name, friction, reversals):
            self.name, self.friction, self.reversals = name, friction, reversals
            self.J_kg_m2 = mill.axis(name).servo.J_kg_m2
            self.B_kg_m2_per_s = mill.axis(name).servo.B_kg_m2_per_s

    fx = dataclasses.replace(mill.axis("X").friction, presliding_um=2.5)
    ident = Identification(mill.name, "log", (_A("X", fx, ((0.2, 0.4, 0.1),)),
                                              _A("Y", mill.axis("Y").friction, ())))
    data = identified_data(mill, ident, presliding=True)
    assert data["axes"]["X"]["friction"]["presliding_um"] == 2.5
    assert "presliding_um" not in data["axes"]["Y"]["friction"]
    # by default the travel is reported, not written: the branch stays an option
    assert "presliding_um" not in identified_data(mill, ident)["axes"]["X"]["friction"]

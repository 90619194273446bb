"""NMPFP with the optional pre-sliding branch (friction.presliding_um,
nmpfp.presliding_scenarios_um, nmpfp.presliding_in): the predictor's rows and states, and
whole compensations of a program with a rest and a start."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from postproc.config import load_machine
from postproc.drive.model import machine_models
from postproc.job import program_reference
from postproc.nmpfp.compensate import compensate
from postproc.nmpfp.predict import Predictor, cost_models

ROOT = Path(__file__).resolve().parents[2]
MACHINE = load_machine(ROOT / "machines" / "mill.yaml")

#: X moves, rests 1 s (longer than nmpfp.rest_samples: a chunk starts after it), moves back.
PROGRAM = """G21 G90 G17
G1 X1 F600
G4 P1
G1 X0 F600
M2
"""


def with_travel(machine, travel_um, **nmpfp):
    axes = tuple(dataclasses.replace(a, friction=dataclasses.replace(
        a.friction, presliding_um=travel_um)) for a in machine.axes)
    return dataclasses.replace(machine, axes=axes,
                               nmpfp=dataclasses.replace(machine.nmpfp, **nmpfp))


def test_rows_are_scales_times_travels_with_the_file_nominal():
    m = with_travel(MACHINE, 2.0, friction_scales=(0.9, 1.0), presliding_scenarios_um=(0.0, 2.0, 6.0))
    model = machine_models(m)[0]
    rows, nom = cost_models(model, m.nmpfp)
    got = np.array([(r.friction.ds_pos_V / model.friction.ds_pos_V, r.friction.presliding_um)
                    for r in rows])
    np.testing.assert_allclose(got, [(0.9, 0.0), (0.9, 2.0), (0.9, 6.0),
                                     (1.0, 0.0), (1.0, 2.0), (1.0, 6.0)])
    assert nom == 4                                 # scale 1.0 with the file's 2 µm
    pred = Predictor.from_model(model, m.nmpfp)
    assert pred.n_models == 6 and pred.state_width == 5
    assert pred.fps[0, 10] == 0.0 and pred.fps[4, 10] == pytest.approx(rows[4].friction_tuple[10])
    # "rest": the windows' rows are rigid, the rest states keep the travels
    r2 = dataclasses.replace(m.nmpfp, presliding_in="rest")
    assert all(r.friction.presliding_um == 0.0 for r in cost_models(model, r2)[0])
    assert Predictor.from_model(model, r2).state_width == 4
    x5 = np.array([[0.0, 0.0, 0.1, 0.0, 1e-4]] * 6)
    assert Predictor.from_model(model, r2).states(x5).shape == (6, 4)


def test_a_rigid_row_beside_soft_ones_keeps_its_state_untouched():
    m = with_travel(MACHINE, 0.0, presliding_scenarios_um=(0.0, 4.0))
    pred = Predictor.from_model(machine_models(m)[0], m.nmpfp)
    x = pred.states(np.array([0.0, 0.0, 0.2, 0.0]))
    assert x.shape == (2, 5) and x[0, 4] == 0.0 and x[1, 4] > 0.0
    out = np.full_like(x, np.nan)
    pred.advance(x, 0.0, np.zeros(10), np.zeros(10), out)
    assert np.all(np.isfinite(out)) and out[0, 4] == 0.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    p = tmp_path_factory.mktemp("presl") / "rest.nc"
    p.write_text(PROGRAM)
    return program_reference(p, MACHINE)


@pytest.mark.parametrize("where", ["cost", "rest"])
def test_compensation_with_pre_sliding_is_finite_and_cuts_its_own_error(reference, where):
    m = with_travel(MACHINE, 3.0, presliding_in=where)
    c = compensate(reference, m)
    assert np.all(np.isfinite(c.u_c_V))
    none = np.abs(c.error_none_um[:, 0]).max()
    comp = np.abs(c.error_comp_um[:, 0]).max()
    assert comp < 0.5 * none, (none, comp)
    rigid = compensate(reference, MACHINE)
    # the creep shows in the prediction: the soft model does not predict the rigid one
    assert not np.array_equal(rigid.error_none_um, c.error_none_um)


def test_clarabel_is_refused_with_pre_sliding_in_the_cost(reference):
    with pytest.raises(ValueError, match="clarabel.*pre-sliding"):
        compensate(reference, with_travel(MACHINE, 3.0), solver="clarabel")

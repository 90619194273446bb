"""The compiled virtual-CNC loop (kernels.run_axis_compiled) against the Python reference
loop (kernels.run_axis): equal to 1e-12 on every plant file, on the spread's plants over a
sample part's segment, with computation delay, motor feedback, DAC saturation and an
online compensator; and the simulator picks the compiled loop only without one."""

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from postproc.canon import Reference
from postproc.config import NOMINAL, Plant, load_plant
from postproc.evaluate.spread import spread_plants
from postproc.plant import kernels
from postproc.plant.simulator import PlantResponse, simulate
from postproc.reference_io import read_reference_csv

TS = 0.001
ROOT = Path(__file__).resolve().parents[2]
PLANT_FILES = sorted((ROOT / "machines" / "plants").glob("*.yaml"))
TOL = 1e-12


def make_reference(position_mm: np.ndarray) -> Reference:
    n = len(position_mm)
    return Reference(t_s=np.arange(n) * TS, position_mm=np.ascontiguousarray(position_mm),
                     line=np.zeros(n, dtype=np.int64), sample_period_s=TS, source="test")


def short_reference(n=1300) -> Reference:
    """From rest through reversals on all axes (and past t = 1 s, where loads start)."""
    t = np.arange(n) * TS
    s = 1.5 * (1.0 - np.cos(2 * np.pi * 1.6 * t))
    return make_reference(np.column_stack([s, -0.7 * s, 0.3 * np.sin(2 * np.pi * 2.3 * t)]))


def feedforward(n: int, seed: int = 4) -> np.ndarray:
    """A smooth u_c table (V), as a feedforward compensation looks."""
    rng = np.random.default_rng(seed)
    return 0.3 * np.cumsum(rng.uniform(-0.02, 0.02, (n, 3)), axis=0)


def python_path(monkeypatch, *args, **kw) -> PlantResponse:
    """simulate() with the Python reference loop in place of the compiled one."""
    with monkeypatch.context() as m:
        m.setattr(kernels, "run_axis_compiled", kernels.run_axis)
        return simulate(*args, **kw)


def max_difference(a: PlantResponse, b: PlantResponse) -> float:
    return max(float(np.max(np.abs(getattr(a, f.name) - getattr(b, f.name))))
               for f in fields(PlantResponse))


def assert_same(a: PlantResponse, b: PlantResponse) -> None:
    for f in fields(PlantResponse):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert np.all(np.isfinite(x)), f.name
        np.testing.assert_allclose(x, y, rtol=0, atol=TOL, err_msg=f.name)


def test_the_compiled_loop_is_compiled():
    assert hasattr(kernels._run_axis_fast, "signatures")      # a numba dispatcher
    with pytest.raises(ValueError, match="online"):
        kernels.run_axis_compiled(None, None, None, None, np.zeros(1), np.zeros(1),
                                  np.zeros(1), np.zeros(1), object(), None)


@pytest.mark.parametrize("path", PLANT_FILES, ids=[p.stem for p in PLANT_FILES])
@pytest.mark.parametrize("with_uc", [False, True], ids=["none", "feedforward"])
def test_compiled_equals_python_on_every_plant_file(monkeypatch, mill, path, with_uc):
    plant = load_plant(path, mill)
    ref = short_reference()
    uc = feedforward(len(ref)) if with_uc else None
    fast = simulate(ref, mill, plant, uc)
    slow = python_path(monkeypatch, ref, mill, plant, uc)
    assert np.max(np.abs(slow.position_mm - slow.position_mm[0])) > 1.0     # it moved
    assert_same(fast, slow)


def test_plant_files_cover_every_friction_class_and_sensor():
    """The parametrised test above reaches each branch of the loop."""
    plants = [load_plant(p) for p in PLANT_FILES]
    axes = [a for p in plants for a in p.axes]
    assert {a.friction_model for a in axes} >= {"stribeck", "lugre", "maxwell_slip"}
    assert any(a.backlash_mm > 0 for a in axes)
    assert any(a.encoder_resolution_mm > 0 for a in axes)
    assert any(a.noise_std_mm > 0 for a in axes)
    assert any(a.dac_bits > 0 for a in axes)
    assert any(a.disturbance.active for a in axes)
    assert any(p.velocity_feedback == "encoder" for p in plants)


def _variants(plant: Plant) -> list[Plant]:
    """What no plant file has: computation delay, motor-side feedback, a DAC that saturates."""
    h = TS / plant.substeps
    motor = tuple(replace(a, position_feedback="motor") for a in plant.axes)
    tight = tuple(replace(a, dac_limit_V=0.4, dac_bits=10) for a in plant.axes)
    return [replace(plant, output_delay_s=3 * h),
            replace(plant, axes=motor, velocity_feedback="encoder"),
            replace(plant, axes=tight, output_delay_s=TS)]


@pytest.mark.parametrize("name", ["backlash_cutting", "lugre_strict", "maxwell_slip_strict"])
def test_compiled_equals_python_with_delay_motor_feedback_and_saturation(monkeypatch, mill,
                                                                          name):
    base = load_plant(ROOT / "machines" / "plants" / f"{name}.yaml", mill)
    ref = short_reference()
    uc = feedforward(len(ref), seed=9)
    for plant in _variants(base):
        fast = simulate(ref, mill, plant, uc)
        slow = python_path(monkeypatch, ref, mill, plant, uc)
        assert_same(fast, slow)
    # the delay and the saturation do change the run (the variants are not no-ops)
    plain = simulate(ref, mill, base, uc)
    assert max_difference(plain, simulate(ref, mill, _variants(base)[0], uc)) > 1e-6
    assert np.max(np.abs(fast.u_a_V)) == pytest.approx(0.4, abs=1e-3)


def test_compiled_equals_python_on_a_sample_part_segment(monkeypatch, root, mill):
    """The spread's plants (the main job's use) over a segment of circle3d, with u_c."""
    ref_all = read_reference_csv(root / "samples" / "circle3d_ref.csv", TS)
    seg = slice(2000, 3500)
    ref = make_reference(ref_all.position_mm[seg])
    uc = feedforward(len(ref), seed=2)
    for plant in (NOMINAL, *spread_plants(mill)):
        fast = simulate(ref, mill, plant, uc)
        slow = python_path(monkeypatch, ref, mill, plant, uc)
        assert_same(fast, slow)


class _Table:
    """An online compensator that replays a table: the Python loop with it must equal the
    compiled loop with the same table as feedforward."""

    def __init__(self, values):
        self.values = values
        self.k = 0
        self.seen = []

    def step(self, R_mm, P_meas_mm):
        self.seen.append(P_meas_mm)
        c = self.values[self.k]
        self.k += 1
        return c


def test_an_online_compensator_runs_the_python_loop(mill):
    plant = load_plant(ROOT / "machines" / "plants" / "lugre_strict.yaml", mill)
    ref = short_reference(600)
    uc = feedforward(len(ref), seed=5)
    online = [_Table(uc[:, j]) for j in range(3)]
    stepped = simulate(ref, mill, plant, None, online)
    assert [o.k for o in online] == [len(ref)] * 3            # stepped once per period
    np.testing.assert_array_equal(online[0].seen, stepped.measured_mm[:, 0])
    assert_same(stepped, simulate(ref, mill, plant, uc))


def _all_plants(mill) -> list[Plant]:
    files = [load_plant(p, mill) for p in PLANT_FILES]
    return [NOMINAL, *spread_plants(mill), *files,
            *(v for p in files if p.name in ("backlash_cutting", "lugre_strict")
              for v in _variants(p))]


def test_the_loop_s_own_max_error_is_the_max_of_its_outputs_bit_for_bit(mill):
    """max_error_compiled (no output written, absent inputs never made) against the max of
    the eight-output run, on every plant file, the spread's plants and the variants."""
    from postproc.plant.simulator import max_error_um

    ref = short_reference()
    uc = feedforward(len(ref), seed=7)
    plants = _all_plants(mill)
    assert any(a.noise_std_mm > 0 for p in plants for a in p.axes)
    assert any(a.disturbance.active for p in plants for a in p.axes)
    for plant in plants:
        for u in (None, uc):
            full = simulate(ref, mill, plant, u).error_um
            np.testing.assert_array_equal(max_error_um(ref, mill, plant, u),
                                          np.max(np.abs(full), axis=0), err_msg=plant.name)


def test_the_loop_s_max_error_keeps_a_nan_and_refuses_short_inputs(mill):
    from postproc.plant.simulator import axis_tuples

    ctrl, mech, fric = axis_tuples(mill.axes[0], NOMINAL.axes[0], TS, 1)
    meas = (0.0, True, False, 10.0, 0.0, 0)
    R = short_reference().position_mm[:, 0].copy()
    state0 = (R[0], 0.0, 0.0, R[0])
    top = kernels.max_error_compiled(ctrl, mech, fric, meas, R, None, None, None, state0)
    zeros = np.zeros_like(R)
    P = kernels.run_axis_compiled(ctrl, mech, fric, meas, R, zeros, zeros, zeros, None,
                                  state0)[0]
    assert top == np.max(np.abs(R - P)) > 0.0
    R[400] = np.nan                       # NaN from there on; np.max says NaN
    assert np.isnan(kernels.max_error_compiled(ctrl, mech, fric, meas, R, None, None, None,
                                               state0))
    with pytest.raises(ValueError, match="u_c has shape"):
        kernels.max_error_compiled(ctrl, mech, fric, meas, R, zeros[1:], None, None, state0)

"""Writers: the registry, option validation, the csv and npz formats, the twincat table fit.

The TwinCAT and Sinumerik files, their rules and validators: tests/writers/test_writers_controllers.py.

The NMPFP optimiser is built elsewhere; these tests build Compensation objects from the
sample reference (samples/circle3d_ref.csv) with a friction feedforward u_c computed from
the machine's own Stribeck model, and the predicted errors from the feed-drive model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from postproc.canon import Compensation, Reference
from postproc.errors import InputError, MachineFileError
from postproc.config import load_machine
from postproc.drive import model
from postproc.writers import WRITERS, csv, get_writer, linuxcnc, npz, twincat
from postproc.writers._common import velocity_mm_s
from postproc.writers._options import read_options

ROOT = Path(__file__).resolve().parents[2]
MACHINE = load_machine(ROOT / "machines" / "mill.yaml")


def load_reference() -> Reference:
    d = np.loadtxt(ROOT / "samples" / "circle3d_ref.csv", delimiter=",", skiprows=1)
    return Reference(t_s=d[:, 0], position_mm=np.ascontiguousarray(d[:, 1:4]),
                     line=d[:, 4].astype(np.int64), sample_period_s=0.001,
                     source="samples/circle3d_ref.csv")


def feedforward_uc(ref: Reference) -> np.ndarray:
    """u_c = the model's sliding friction at the reference speed (eq. 7), per axis, V."""
    v = velocity_mm_s(ref.position_mm, ref.sample_period_s)
    uc = np.zeros_like(v)
    for j, a in enumerate(MACHINE.axes):
        p = a.friction
        w = v[:, j] / a.servo.rg_mm_per_rad
        pos = p.ds_pos_V * np.exp(-w / p.omega1_pos_rad_s) + p.dc_pos_V * (
            1 - np.exp(-w / p.omega2_pos_rad_s))
        neg = p.ds_neg_V * np.exp(-w / p.omega1_neg_rad_s) + p.dc_neg_V * (
            1 - np.exp(-w / p.omega2_neg_rad_s))
        uc[:, j] = np.where(w > p.omega_zero_rad_s, pos,
                            np.where(w < -p.omega_zero_rad_s, neg, 0.0))
    return uc


def make_comp(ref: Reference, uc: np.ndarray) -> Compensation:
    models = model.machine_models(MACHINE)
    none = model.simulate(ref, models).error_um
    comp = model.simulate(ref, models, uc).error_um
    return Compensation(reference=ref, u_c_V=uc, error_none_um=none, error_comp_um=comp,
                        stats={"source": "test feedforward"})


@pytest.fixture(scope="module")
def comp() -> Compensation:
    ref = load_reference()
    return make_comp(ref, feedforward_uc(ref))


# --------------------------------------------------------------------------- registry
def test_registry_is_explicit_and_complete():
    assert set(WRITERS) == {"csv", "linuxcnc", "twincat", "sinumerik", "npz"}
    for name, mod in WRITERS.items():
        assert mod.NAME == name
        line = mod.describe()
        assert line and "\n" not in line
        assert callable(mod.write) and isinstance(mod.OPTIONS, dict)
    assert get_writer("linuxcnc") is linuxcnc


def test_unknown_writer_lists_known_names():
    with pytest.raises(InputError) as e:
        get_writer("fanuc")
    for name in WRITERS:
        assert name in str(e.value)
    assert "fanuc" in str(e.value)


# --------------------------------------------------------------------------- options
def test_unknown_option_names_key_value_and_suggestion():
    with pytest.raises(MachineFileError) as e:
        read_options("linuxcnc", {"digitl_out": 3}, linuxcnc.OPTIONS, "m.yaml")
    msg = str(e.value)
    assert "controller.linuxcnc.digitl_out" in msg and "3" in msg
    assert "did you mean 'digital_out'" in msg and msg.startswith("m.yaml")
    assert e.value.exit_code == 2


def test_bad_option_values_are_refused():
    for opts, key in (({"digital_out": 64}, "digital_out"), ({"digital_out": True}, "digital_out"),
                      ({"output_scale_per_V": 0}, "output_scale_per_V"),
                      ({"bias_pins": {"Q": "pid.0.bias"}}, "bias_pins"),
                      ({"bias_pins": {"X": "pid 0 bias"}}, "bias_pins"),
                      ({"start": "first_rapid"}, "start")):
        with pytest.raises(MachineFileError, match=f"controller.linuxcnc.{key}"):
            read_options("linuxcnc", opts, linuxcnc.OPTIONS)
    with pytest.raises(MachineFileError, match="takes no options"):
        read_options("csv", {"precision": 3}, csv.OPTIONS)


def test_options_defaults_and_mapping_merge():
    o = read_options("linuxcnc", {"bias_pins": {"Y": "pid.y.bias"}}, linuxcnc.OPTIONS)
    assert o["bias_pins"] == {"X": "pid.0.bias", "Y": "pid.y.bias", "Z": "pid.2.bias"}
    assert o["digital_out"] == 0 and o["output_scale_per_V"] == 1.0
    assert linuxcnc.OPTIONS["bias_pins"].default["Y"] == "pid.1.bias"  # default not mutated


# --------------------------------------------------------------------------- csv
def test_csv_round_trip(tmp_path, comp):
    files = csv.write(comp, MACHINE, tmp_path, "part", None, {})
    assert files == [tmp_path / "part.uc.csv"]
    text = files[0].read_text()
    assert text.splitlines()[0] == "t_s,line,x_ref_mm,y_ref_mm,z_ref_mm,uc_x_V,uc_y_V,uc_z_V"
    d = np.loadtxt(files[0], delimiter=",", skiprows=1)
    ref = comp.reference
    assert d.shape == (len(ref), 8)
    np.testing.assert_allclose(d[:, 0], ref.t_s, atol=5e-7)
    np.testing.assert_array_equal(d[:, 1], ref.line)
    np.testing.assert_allclose(d[:, 2:5], ref.position_mm, atol=5e-10)
    np.testing.assert_allclose(d[:, 5:8], comp.u_c_V, atol=5e-10)


def test_csv_written_block_by_block_is_the_whole_table_s_text(tmp_path, comp, monkeypatch):
    """The table is formatted a block of rows at a time (memory); the text is savetxt's of
    the whole (N, 8) table, byte for byte."""
    ref = comp.reference
    table = np.column_stack([ref.t_s, ref.line, ref.position_mm, comp.u_c_V])
    whole = tmp_path / "whole.csv"
    with open(whole, "w", encoding="ascii", newline="\n") as f:
        np.savetxt(f, table, fmt=["%.6f", "%d"] + ["%.9f"] * 6, delimiter=",",
                   header=csv.HEADER, comments="")
    monkeypatch.setattr(csv, "BLOCK_ROWS", 333)
    assert len(ref) > 3 * 333
    (out,) = csv.write(comp, MACHINE, tmp_path, "blocks", None, {})
    assert out.read_bytes() == whole.read_bytes()


def test_writers_refuse_malformed_compensation(tmp_path, comp):
    bad = Compensation(comp.reference, comp.u_c_V[:, :2], comp.error_none_um, comp.error_comp_um)
    with pytest.raises(ValueError, match="u_c_V has shape"):
        csv.write(bad, MACHINE, tmp_path, "part", None, {})
    uc = comp.u_c_V.copy()
    uc[5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        npz.write(Compensation(comp.reference, uc, comp.error_none_um, comp.error_comp_um),
                  MACHINE, tmp_path, "part", None, {})


# --------------------------------------------------------------------------- npz
@pytest.mark.parametrize("compressed", [True, False])
def test_npz_round_trip_without_pickle(tmp_path, comp, compressed):
    files = npz.write(comp, MACHINE, tmp_path, "part", None, {"compressed": compressed})
    assert files == [tmp_path / "part.npz"]
    with np.load(files[0], allow_pickle=False) as z:
        assert set(z.files) == {"t_s", "line", "references_mm", "u_c_V", "error_none_um",
                                "error_comp_um", "sample_period_s"}
        np.testing.assert_array_equal(z["references_mm"], comp.reference.position_mm)
        np.testing.assert_array_equal(z["u_c_V"], comp.u_c_V)
        np.testing.assert_array_equal(z["error_none_um"], comp.error_none_um)
        np.testing.assert_array_equal(z["error_comp_um"], comp.error_comp_um)
        np.testing.assert_array_equal(z["line"], comp.reference.line)
        assert z["line"].dtype == np.int64 and float(z["sample_period_s"]) == 0.001


# --------------------------------------------------------------------------- twincat
def _static_map_comp() -> tuple[Compensation, np.ndarray]:
    """A u_c the table can represent exactly: sign(v) * (0.4 + 0.02 |v|) per axis."""
    ref = load_reference()
    v = velocity_mm_s(ref.position_mm, ref.sample_period_s)
    uc = np.where(np.abs(v) > 1e-6, np.sign(v) * (0.4 + 0.02 * np.abs(v)), 0.0)
    return make_comp(ref, uc), v


def test_twincat_fit_recovers_a_static_map():
    comp, v = _static_map_comp()
    tables = twincat.fit_tables(comp, MACHINE, entries=12)
    for j, t in enumerate(tables):
        assert t.speed_mm_s[0] == 0 and np.all(np.diff(t.speed_mm_s) > 0)
        # the list serves every program: its nodes reach the machine's feed limit at least
        np.testing.assert_allclose(t.speed_mm_s[-1], max(np.abs(v[:, j]).max(),
                                                         MACHINE.motion.feed_max_mm_s))
        inside = t.speed_mm_s <= np.abs(v[:, j]).max()      # the data decide where they exist
        np.testing.assert_allclose(t.u_V[inside], 0.4 + 0.02 * t.speed_mm_s[inside], atol=2e-3)
        np.testing.assert_allclose(twincat.table_signal(t, v[:, j]), comp.u_c_V[:, j], atol=2e-3)
        assert t.rms_fit_V < 1e-3


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=50))
def test_table_signal_is_odd_and_zero_at_rest(vs):
    t = twincat.FrictionTable("X", np.array([0.0, 10.0, 20.0]), np.array([0.5, 0.6, 0.65]), 0.0)
    v = np.array(vs)
    np.testing.assert_array_equal(twincat.table_signal(t, -v), -twincat.table_signal(t, v))
    u = twincat.table_signal(t, v)
    assert np.all(u[np.abs(v) <= 1e-6] == 0)
    moving = np.abs(v) > 1e-6
    assert np.all(np.abs(u[moving]) >= 0.5) and np.all(np.abs(u) <= 0.65)


def test_twincat_table_from_model_prior_where_no_data():
    ref = load_reference()
    uc = np.zeros((len(ref), 3))
    still = Reference(ref.t_s, np.zeros_like(ref.position_mm), ref.line, ref.sample_period_s)
    t = twincat.fit_tables(make_comp(still, uc), MACHINE, entries=5)[0]
    p = MACHINE.axes[0].friction
    # No motion at all: the table is eq. (7) at s = 0: the mean static level.
    np.testing.assert_allclose(t.u_V[0], 0.5 * (p.ds_pos_V - p.ds_neg_V))


def test_twincat_table_keeps_part_of_the_feedforward_gain(comp):
    """The virtual CNC on the table signal: better than nothing, not better than u_c."""
    tables = twincat.fit_tables(comp, MACHINE, entries=16)
    u_table = twincat.table_compensation(comp, tables)
    err_table = model.simulate(comp.reference, model.machine_models(MACHINE), u_table).error_um
    rms = lambda e: np.sqrt(np.mean(e ** 2, axis=0))  # noqa: E731
    none, full, table = rms(comp.error_none_um), rms(comp.error_comp_um), rms(err_table)
    kept = (none - table) / (none - full)
    print("RMS error um none", none, "u_c", full, "table", table, "gain kept", kept)
    assert np.all(full < none)
    assert np.all(table < none)

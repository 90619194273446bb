"""Round trip: identification program -> virtual CNC with known parameters -> log -> identify.

    stage 1  `postproc identify --plan` writes ident.nc; read_program -> planner.plan()
             -> .reference(), planned with motion.feed_max_mm_s raised to the program's
             top feed (plan.machine_for_plan: what a user does for the run). At the
             part limit of 20 mm/s Z reaches only 3 rad/s: clamped by the planner, the
             default program leaves Z's B at -10 %; written with --max-speed 20, +6 %
             (measured on the Stribeck CNC of stage 2; at 45 mm/s: +0.1 %).
    stage 2  the virtual CNC of postproc.plant runs it on the *true* machine, once with
             Stribeck friction (eq. 7) and once with LuGre friction whose Stribeck curve is
             eq. (7)'s (pre-sliding the fit does not model); the loop closes on a 0.1 µm
             encoder with 0.1 µm rms noise, velocity from its difference, 16-bit DAC
             (seeded). The log holds what the board sees: R(k), the fed-back position and
             the DAC output u_a(k).
    stage 3  `postproc identify LOG --machine mill.yaml -o identified.yaml` (the CLI).
    stage 4  NMPFP with identified.yaml on the circle, judged on the true plant, beside
             NMPFP with the true file (separates identification error from optimiser limits).

The true machine differs from mill.yaml (J, B and every friction value scaled, Ω₁ ≠ Ω₂),
and mill.yaml is the machine file given to `identify`, so recovering the true values
cannot come from the given file.
"""

import copy
import dataclasses
import json

import numpy as np
import pytest

from postproc.canon import Reference
from postproc.cli import main
from postproc.identify.log import IdentLog, write_log
from postproc.identify.plan import machine_for_plan, make_plan
from postproc.interp.frontend import read_program
from postproc.interp.planner import plan
from postproc.config import (AXIS_NAMES, LuGreParams, Machine, Plant, PlantAxis, load_machine,
                             scaled_machine)
from postproc.nmpfp.compensate import compensate
from postproc.drive.model import machine_models, simulate
from postproc.plant.simulator import simulate as run_cnc
from postproc.reference_io import read_reference_csv

#: The module builds the whole identification chain on the virtual CNC once (about a minute)
#: and five NMPFP runs of the circle on its module fixtures: under pytest-xdist its tests
#: stay in one worker, so that is done once, not once per worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("identify_roundtrip")]

# true machine = mill.yaml with these factors (friction levels of both signs, Ω magnitudes)
TRUE_FACTORS = {"J_kg_m2": 1.3, "B_kg_m2_per_s": 0.75, "ds": 1.15, "dc": 1.1,
                "omega1": 0.8, "omega2": 1.25}
ENCODER_MM = 1e-4                       # linear scale, in the loop
NOISE_MM = 1e-4
DAC_BITS = 16
# LuGre bristles (V/rad, V·s/rad) as machines/plants/lugre_strict.yaml: ~3 µm pre-sliding
LUGRE = {"X": (400.0, 0.7), "Y": (450.0, 0.8), "Z": (1300.0, 2.7)}
# 4 sub-steps resolve the 65-95 Hz bristle modes (ωh <= 0.15) at a test's cost
PLANTS = {"stribeck": (1, 20010), "lugre": (4, 20011)}      # substeps, seed


def true_machine(mill: Machine) -> Machine:
    return scaled_machine(mill, TRUE_FACTORS, "true-machine")


def board_plant(kind: str) -> Plant:
    """The virtual CNC around the true machine: friction model, sensors, DAC (seeded)."""
    substeps, seed = PLANTS[kind]
    axes = tuple(PlantAxis(friction_model=kind,
                           lugre=LuGreParams(*LUGRE[a], 0.0) if kind == "lugre" else None,
                           encoder_resolution_mm=ENCODER_MM, noise_std_mm=NOISE_MM,
                           dac_bits=DAC_BITS) for a in AXIS_NAMES)
    return Plant(name=kind, substeps=substeps, seed=seed, velocity_feedback="encoder",
                 axes=axes)


# --------------------------------------------------------------------------- stage 1
def identification_reference(mill: Machine, gcode_path) -> Reference:
    """The motion of ``gcode_path`` through the front end and the planner."""
    run_machine = machine_for_plan(mill, make_plan(mill))
    assert run_machine.motion.feed_max_mm_s > mill.motion.feed_max_mm_s
    return plan(read_program(gcode_path, run_machine), run_machine).reference()


# --------------------------------------------------------------------------- stage 2
def run_on_plant(reference: Reference, true: Machine, plant: Plant) -> IdentLog:
    """Run the reference on the virtual CNC and log it as the board would."""
    r = run_cnc(reference, true, plant)
    return IdentLog(reference.t_s, reference.position_mm.copy(), r.measured_mm, r.u_a_V,
                    np.ones(3, dtype=bool), true.sample_period_s, plant.name)


# --------------------------------------------------------------------------- the chain
@pytest.fixture(scope="module")
def chain(tmp_path_factory, mill, root):
    work = tmp_path_factory.mktemp("identify")
    mill_path = root / "machines" / "mill.yaml"
    assert main(["identify", "--plan", "--machine", str(mill_path),
                 "-o", str(work / "ident.nc")]) == 0
    true = true_machine(mill)
    reference = identification_reference(mill, work / "ident.nc")
    out = {"work": work, "true": true, "reference": reference, "identified": {}}
    for kind in PLANTS:
        write_log(work / f"{kind}.csv", run_on_plant(reference, true, board_plant(kind)))
        path = work / f"{kind}.yaml"
        assert main(["identify", str(work / f"{kind}.csv"), "--machine", str(mill_path),
                     "-o", str(path)]) == 0
        out["identified"][kind] = load_machine(path)
    return out


@pytest.fixture(scope="module")
def roundtrip(chain):
    """The Stribeck plant's run (the file checks need one)."""
    return {"work": chain["work"], "plant": chain["true"],
            "identified": chain["identified"]["stribeck"], "log": chain["work"] / "stribeck.csv"}


def test_planned_run_reaches_the_fast_speeds(chain, mill):
    # the planner must not clamp the passes B needs: Z at 90 % of 50 mm/s, not 20 mm/s
    v = np.abs(np.diff(chain["reference"].position_mm, axis=0)).max(axis=0) / mill.sample_period_s
    assert np.all(v > 40.0), v


FRICTION_LEVELS = ("ds_pos_V", "ds_neg_V", "dc_pos_V", "dc_neg_V")


@pytest.mark.parametrize("kind", PLANTS)
@pytest.mark.parametrize("axis", AXIS_NAMES)
def test_recovers_friction_levels_within_5_percent_and_J_B_within_10(chain, mill, kind, axis):
    true = chain["true"].axis(axis)
    got = chain["identified"][kind].axis(axis)
    prior = mill.axis(axis)
    for k in FRICTION_LEVELS:
        t, g = getattr(true.friction, k), getattr(got.friction, k)
        assert g == pytest.approx(t, rel=0.05), k
        # and not by keeping the given file's value: the plant is 10-15 % away from it
        assert abs(getattr(prior.friction, k) / t - 1) > 0.08
    for k in ("J_kg_m2", "B_kg_m2_per_s"):
        assert getattr(got.servo, k) == pytest.approx(getattr(true.servo, k), rel=0.10), k
        assert abs(getattr(prior.servo, k) / getattr(true.servo, k) - 1) > 0.2
    assert got.friction.omega_zero_rad_s == prior.friction.omega_zero_rad_s


def test_machine_file_keeps_everything_else(roundtrip, mill):
    got = roundtrip["identified"]
    assert (got.name, got.sample_period_s) == (mill.name, mill.sample_period_s)
    assert (got.motion, got.nmpfp, got.setup, got.controller) == (
        mill.motion, mill.nmpfp, mill.setup, mill.controller)
    for a, b in zip(got.axes, mill.axes):
        assert (a.controller, a.limits) == (b.controller, b.limits)
        assert (a.servo.Ka_A_per_V, a.servo.Kt_Nm_per_A, a.servo.rg_mm_per_rad) == (
            b.servo.Ka_A_per_V, b.servo.Kt_Nm_per_A, b.servo.rg_mm_per_rad)
        assert a.friction.stick == b.friction.stick


def test_machine_file_keeps_the_stick_reading_of_the_given_file(roundtrip, mill, tmp_path):
    import yaml
    data = copy.deepcopy(mill.raw)
    data["axes"]["Z"]["friction"]["stick"] = "paper"
    given = tmp_path / "paper_z.yaml"
    given.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "ident_paper_z.yaml"
    assert main(["identify", str(roundtrip["log"]), "--machine", str(given), "-o", str(out),
                 "--axes", "Y,Z"]) == 0
    assert yaml.safe_load(out.read_text())["axes"]["Z"]["friction"]["stick"] == "paper"
    got = load_machine(out)
    assert (got.axis("X").friction.stick, got.axis("Y").friction.stick,
            got.axis("Z").friction.stick) == ("karnopp", "karnopp", "paper")
    # the stick reading is not fitted: the values are those of the default reading's run
    assert got.axis("Z").friction.ds_pos_V == roundtrip["identified"].axis("Z").friction.ds_pos_V


def test_report_and_plot_are_written(roundtrip):
    work = roundtrip["work"]
    png = work / "stribeck.stribeck.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    rep = json.loads((work / "stribeck.identify.json").read_text())
    for a in AXIS_NAMES:
        p = rep["axes"][a]["parameters"]
        for k in FRICTION_LEVELS + ("J_kg_m2", "B_kg_m2_per_s"):
            assert np.isfinite(p[k]["sigma"]) and p[k]["sigma"] > 0
            # each reported value sits within 6 of its own sigmas of the truth or within 1 %
            t = {**{f: getattr(roundtrip["plant"].axis(a).friction, f) for f in FRICTION_LEVELS},
                 "J_kg_m2": roundtrip["plant"].axis(a).servo.J_kg_m2,
                 "B_kg_m2_per_s": roundtrip["plant"].axis(a).servo.B_kg_m2_per_s}[k]
            assert abs(p[k]["value"] - t) <= max(6 * p[k]["sigma"], 0.01 * abs(t)), (a, k)
        assert rep["axes"][a]["steady_points"]["used"] >= 30


def _max_errors_um(reference, machine):
    resp = simulate(reference, machine_models(machine))
    return np.abs(resp.error_um).max(axis=0)


@pytest.fixture(scope="module")
def circle(root, mill):
    return read_reference_csv(root / "samples" / "circle3d_ref.csv", mill.sample_period_s)


@pytest.mark.parametrize("kind", PLANTS)
def test_identified_model_predicts_the_circle_like_the_plant(chain, mill, circle, kind):
    on_plant = _max_errors_um(circle, chain["true"])
    predicted = _max_errors_um(circle, chain["identified"][kind])
    with_prior = _max_errors_um(circle, mill)
    np.testing.assert_allclose(predicted, on_plant, rtol=0.05)
    # the given file would not have done: its prediction is off by more
    assert np.all(np.abs(with_prior - on_plant) > 3 * np.abs(predicted - on_plant))


@pytest.fixture(scope="module")
def nmpfp(chain, circle):
    """u_c of the circle from each identified file and from the true file."""
    files = {**chain["identified"], "true": chain["true"]}
    return {name: compensate(circle, m).u_c_V for name, m in files.items()}


def _reduction(circle, true, plant, u_c_V):
    none = np.abs(run_cnc(circle, true, plant).error_um).max(axis=0)
    comp = np.abs(run_cnc(circle, true, plant, u_c_V).error_um).max(axis=0)
    return 1.0 - comp / none, none, comp


# On the Stribeck CNC the u_c holds u_a at Z's static level d_s+ as the drive slows into
# its reversal (the stick band), where one 16-bit DAC step decides stick or slip: the
# robustness of NMPFP's solution at stiction, not an identification error (the true file
# does no better). The figures are in the issue notes, not here, where they go stale.
NMPFP_GAP = ("default cost: on the Stribeck CNC Z falls short of the target with the "
             "identified file and equally with the TRUE file: u_c balances u_a on Z's static "
             "level before its reversal, and the CNC's DAC step / encoder flip the stick "
             "decision; the break-away margin (next test) meets the target")


@pytest.mark.parametrize("kind", [pytest.param("stribeck", marks=pytest.mark.xfail(
    strict=True, reason=NMPFP_GAP)), "lugre"])
def test_nmpfp_with_identified_file_reduces_circle_error_on_the_plant(chain, circle, nmpfp,
                                                                      kind):
    red, none, comp = _reduction(circle, chain["true"], board_plant(kind), nmpfp[kind])
    print(f"{kind} CNC, identified file: none {np.round(none, 1)} -> "
          f"{np.round(comp, 1)} um, reduction {np.round(100 * red, 1)} %")
    assert np.all(red >= 0.6), (none, comp)


def with_breakaway_margin(machine: Machine) -> Machine:
    """The machine file with NMPFP's break-away margin on: the cost averages models whose
    static levels d_s± are 0.97, 1 and 1.03 times the file's (nmpfp.friction_scales with
    friction_scales_levels: static), so u_c no longer balances u_a on the static level."""
    cfg = dataclasses.replace(machine.nmpfp, friction_scales=(0.97, 1.0, 1.03),
                              friction_scales_levels="static")
    return dataclasses.replace(machine, nmpfp=cfg)


@pytest.fixture(scope="module")
def nmpfp_margin(chain, circle):
    return {kind: compensate(circle, with_breakaway_margin(m)).u_c_V
            for kind, m in chain["identified"].items()}


@pytest.mark.parametrize("kind", PLANTS)
def test_nmpfp_with_identified_file_and_breakaway_margin_meets_the_target(chain, circle,
                                                                         nmpfp_margin, kind):
    """Issue 7's target, met with the margin set in the machine file (see NMPFP_GAP)."""
    red, none, comp = _reduction(circle, chain["true"], board_plant(kind), nmpfp_margin[kind])
    print(f"{kind} CNC, identified file + margin: none {np.round(none, 1)} -> "
          f"{np.round(comp, 1)} um, reduction {np.round(100 * red, 1)} %")
    assert np.all(red >= 0.6), (none, comp)


@pytest.mark.parametrize("kind", PLANTS)
def test_nmpfp_with_identified_file_does_as_well_as_with_the_true_file(chain, circle, nmpfp,
                                                                       kind):
    plant = board_plant(kind)
    red, _, _ = _reduction(circle, chain["true"], plant, nmpfp[kind])
    red_true, _, _ = _reduction(circle, chain["true"], plant, nmpfp["true"])
    # identification error costs at most 5 points of reduction on any axis
    assert np.all(red >= red_true - 0.05), (red, red_true)
    assert np.all(red >= 0.5), red


def test_nmpfp_with_identified_file_reduces_circle_error_on_the_exact_model(chain, circle,
                                                                            nmpfp):
    # without the CNC's sensors and DAC (the model's own loop) the identified file meets
    # the target (the true file: Z -91 %, the knife edge of NMPFP_GAP again). Under
    # Clarabel (the default until DAQP) the Stribeck-identified file's u_c put the true
    # model's Z into a stick-slip cycle after its reversal (Z -56 %); DAQP's exact steps,
    # like PIQP's, do not (Z 77.3 -> 17.0 µm, -78 %; LuGre-identified 7.2 µm).
    models = machine_models(chain["true"])
    for kind in PLANTS:
        none = np.abs(simulate(circle, models).error_um).max(axis=0)
        comp = np.abs(simulate(circle, models, nmpfp[kind]).error_um).max(axis=0)
        print(f"{kind}-identified file on the exact model: none {np.round(none, 1)} -> "
              f"{np.round(comp, 1)} um")
        assert np.all(comp <= 0.4 * none), (kind, none, comp)


def test_axes_option_identifies_only_those_and_keeps_the_rest(roundtrip, mill, root):
    work = roundtrip["work"]
    out = work / "only_x.yaml"
    assert main(["identify", str(roundtrip["log"]), "--machine",
                 str(root / "machines" / "mill.yaml"), "-o", str(out), "--axes", "X"]) == 0
    got = load_machine(out)
    assert got.axis("X") == roundtrip["identified"].axis("X")
    assert got.axis("Y") == mill.axis("Y") and got.axis("Z") == mill.axis("Z")


def test_presliding_flag_writes_the_reversal_tests_travel(chain, mill, root, tmp_path):
    """The whole plan, its reversal test included, on the LuGre board: ``--presliding``
    writes friction.presliding_um (the identified d̄_s over the fitted stiffness), between
    the multiples of σ0's travel of tests/identify/test_identify_presliding.py; without
    the flag the file has no such key (the chain's own files) and the optimiser stays rigid."""
    from tests.identify.test_identify_presliding import LUGRE_FIT_RANGE

    out = tmp_path / "lugre_presl.yaml"
    assert main(["identify", str(chain["work"] / "lugre.csv"), "--machine",
                 str(root / "machines" / "mill.yaml"), "-o", str(out), "--presliding"]) == 0
    got = load_machine(out)
    default = chain["identified"]["lugre"]
    true = chain["true"]
    for a in AXIS_NAMES:
        assert default.axis(a).friction.presliding_um == 0.0
        f = true.axis(a).friction
        sigma0_travel_um = (0.5 * (f.ds_pos_V - f.ds_neg_V) / LUGRE[a][0]
                            * true.axis(a).servo.rg_mm_per_rad * 1e3)
        travel = got.axis(a).friction.presliding_um
        lo, hi = LUGRE_FIT_RANGE
        assert lo * sigma0_travel_um <= travel <= hi * sigma0_travel_um, (a, travel)

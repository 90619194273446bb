"""Loader discipline for machine and plant files (issue 16, items 2, 3 and 5).

Each case goes through the command line as a user would meet it: exit code 2, a message
naming the file and where in it, no traceback, and (for the main job) nothing written.
"""

import os
import time

import pytest
import yaml

from postproc.cli import main
from postproc.config import MAX_FILE_BYTES, load_machine, load_plant, parse_machine
from postproc.config.stability import spectral_radius
from postproc.errors import MachineFileError

PLANT = ("plant:\n  name: p\n  axes:\n    X:\n      inertia_scale: 1.1\n"
         "      friction: {model: lugre, sigma0_V_per_rad: 400.0}\n")


@pytest.fixture()
def mill_text(root) -> str:
    return (root / "machines" / "mill.yaml").read_text(encoding="utf-8")


@pytest.fixture()
def raw(mill_text):
    return yaml.safe_load(mill_text)


def refused(capsys, argv) -> str:
    """Run the command line, assert it refuses with exit 2 and no traceback, return stderr."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("postproc: error: ")
    return err


def moves(path, part):
    return ["moves", part, "--machine", path]


# --------------------------------------------------------------------------- item 2: encodings
@pytest.mark.parametrize("encoding,bom", [("utf-8", b""), ("utf-8", b"\xef\xbb\xbf"),
                                          ("utf-16-le", b"\xff\xfe"),
                                          ("utf-16-be", b"\xfe\xff")])
def test_utf8_and_utf16_with_bom_load(tmp_path, mill_text, encoding, bom):
    text = mill_text.replace("(1 kHz control board)", "(1 kHz Regelkarte, A/V Verstärker)")
    m = tmp_path / "m.yaml"
    m.write_bytes(bom + text.encode(encoding))
    assert load_machine(m).axes == load_machine_text(tmp_path, mill_text).axes
    p = tmp_path / "p.yaml"
    p.write_bytes(bom + ("# Verstärker\n" + PLANT).encode(encoding))
    assert load_plant(p).axes[0].inertia_scale == 1.1


def load_machine_text(tmp_path, text):
    ref = tmp_path / "ref.yaml"
    ref.write_text(text, encoding="utf-8")
    return load_machine(ref)


def test_latin1_comment_names_the_byte_offset(tmp_path, mill_text, part, capsys):
    """Issue 16 item 2: a German editor's Latin-1 comment gave a UnicodeDecodeError traceback."""
    data = mill_text.encode("utf-8").replace(b"# s, T_s", "# A/V Verstärker, T_s".encode("latin-1"))
    offset = data.index(b"\xe4")
    m = tmp_path / "m.yaml"
    m.write_bytes(data)
    err = refused(capsys, moves(m, part))
    line = data[:offset].count(b"\n") + 1
    assert f"{m}: line {line}: byte offset {offset}: 0xE4 is not UTF-8" in err
    p = tmp_path / "p.yaml"
    p.write_bytes("# A/V Verstärker\n".encode("latin-1") + PLANT.encode())
    with pytest.raises(MachineFileError, match=r"line 1: byte offset 11: 0xE4"):
        load_plant(p)


def test_utf16_without_bom_and_utf32_are_refused(tmp_path, mill_text, part, capsys):
    m = tmp_path / "m.yaml"
    m.write_bytes(mill_text.encode("utf-16-le"))            # no byte order mark
    err = refused(capsys, moves(m, part))
    assert "line 1: byte offset 1: NUL byte" in err and "byte order mark" in err
    m.write_bytes(mill_text.encode("utf-32"))               # with its BOM
    assert "UTF-32" in refused(capsys, moves(m, part))
    m.write_bytes(b"\xff\xfe" + "name: mill\n".encode("utf-16-le")[:-1])   # odd byte count
    assert "byte offset 2" in refused(capsys, moves(m, part))


# --------------------------------------------------------------------------- item 3: ranges
# Each value of issue 16 item 3 (it exhausted memory or produced a non-finite
# compensation), and the range the message must state.
ITEM3 = [
    (("motion", "jerk_max_mm_s3"), 1e-9, "[10, 1e+07]"),
    (("motion", "acceleration_max_mm_s2"), 1e-6, "[1, 100000]"),
    (("sample_period_s",), 1e-6, "[0.0001, 0.01]"),
    (("axes", "Y", "limits", "velocity_mm_s"), 1e-6, "[0.1, 2000]"),
    (("motion", "feed_max_mm_s"), 1e-6, "[0.1, 2000]"),
    (("axes", "Z", "controller", "Kp_rad_per_mm_s"), 1e9, "[0.01, 10000]"),
    (("axes", "X", "controller", "Tv_s"), 1e-12, "[0.0001, 100]"),
    (("sample_period_s",), 0.1, "[0.0001, 0.01]"),
    (("axes", "X", "limits", "jerk_mm_s3"), 1e-9, "[10, 1e+07]"),
    (("axes", "X", "limits", "acceleration_mm_s2"), 1e-6, "[1, 100000]"),
]


def _set(raw, path, value):
    node = raw
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


@pytest.mark.parametrize("path,value,allowed", ITEM3)
def test_item3_values_are_refused_naming_key_axis_value_and_range(tmp_path, raw, part, capsys,
                                                                  path, value, allowed):
    _set(raw, path, value)
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump(raw))
    before = sorted(os.listdir(tmp_path))
    err = refused(capsys, [part, "--machine", m])           # the main job
    assert f"{m}: {'.'.join(path)}: must be in {allowed} (got {value!r})" in err
    assert sorted(os.listdir(tmp_path)) == before           # nothing written


@pytest.mark.parametrize("text,key", [
    ("travel_mm: [-.inf, .inf]", "axes.X.limits.travel_mm"),
    ("travel_mm: [-1.0e12, 150.0]", "axes.X.limits.travel_mm"),
    ("velocity_mm_s: .nan", "axes.X.limits.velocity_mm_s"),
])
def test_infinite_or_huge_travel_is_refused(tmp_path, mill_text, part, capsys, text, key):
    old = "travel_mm: [-150.0, 150.0]" if "travel" in text else "velocity_mm_s: 50.0       # mm/s"
    assert old in mill_text
    m = tmp_path / "m.yaml"
    m.write_text(mill_text.replace(old, text, 1))
    err = refused(capsys, moves(m, part))
    assert f"{key}: must be" in err


def test_a_400_digit_number_is_refused_by_the_reader(tmp_path, mill_text, part, capsys):
    m = tmp_path / "m.yaml"
    m.write_text(mill_text.replace("n_p: 100 ", "n_p: " + "9" * 400 + " ", 1))
    err = refused(capsys, moves(m, part))
    assert "a number of 400 characters (at most 40)" in err and "line " in err
    assert len(err) < 400


def test_numbers_are_bounded_even_from_python_data(raw):
    """parse_machine is public: a huge int from Python must not reach float() unguarded."""
    raw["nmpfp"]["du_max_V"] = 10 ** 400
    with pytest.raises(MachineFileError, match="nmpfp.du_max_V: must be finite"):
        parse_machine(raw, "m.yaml")
    raw["nmpfp"]["du_max_V"] = 0.03
    raw["nmpfp"]["n_p"] = raw["nmpfp"]["n_c"] = 10 ** 12
    with pytest.raises(MachineFileError, match="nmpfp.n_p: must be at most 1000"):
        parse_machine(raw, "m.yaml")


def test_plant_ranges(tmp_path, capsys, root):
    p = tmp_path / "p.yaml"
    p.write_text("plant:\n  axes:\n    Y:\n      inertia_scale: 1.0e-9\n")
    err = refused(capsys, ["evaluate", root / "samples" / "circle3d_ref.csv", "--machine",
                           root / "machines" / "mill.yaml", "--plant", p, "--no-figures",
                           "-o", tmp_path])
    assert f"{p}: plant.axes.Y.inertia_scale: must be in [0.1, 10] (got 1e-09)" in err
    p.write_text("plant:\n  axes:\n    Z:\n      friction: {model: lugre, sigma0_V_per_rad: 1.0e12}\n")
    with pytest.raises(MachineFileError, match=r"plant.axes.Z.friction.sigma0_V_per_rad: must be "
                                               r"in \[0, 1e\+07\] \(got 1000000000000.0\)"):
        load_plant(p)


# --------------------------------------------------------------------------- item 3: stability
def test_committed_loops_are_stable(mill):
    for a in mill.axes:
        assert 0.9 < spectral_radius(a, mill.sample_period_s) < 1.0


def test_unstable_controller_in_range_is_refused_naming_the_axis(tmp_path, raw, part, capsys):
    raw["axes"]["Y"]["controller"]["Kp_rad_per_mm_s"] = 1e4      # inside its range
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump(raw))
    # the main job steps the drive: refused at load, nothing written
    err = refused(capsys, [part, "--machine", m, "-o", tmp_path / "out"])
    assert not (tmp_path / "out").exists()
    assert f"{m}: axes.Y.controller: the closed loop of axis Y" in err
    assert "unstable: spectral radius 1.4" in err and "'Kp_rad_per_mm_s': 10000.0" in err
    # `moves` reads the set-up only and skips the check (start-up: it builds the drive model)
    assert main(["moves", str(part), "--machine", str(m)]) == 0
    assert '"type"' in capsys.readouterr().out
    raw["axes"]["Y"]["controller"]["Kp_rad_per_mm_s"] = 102.2
    raw["axes"]["X"]["controller"]["Tv_s"] = 1e-4
    with pytest.raises(MachineFileError, match=r"axes.X.controller: .* spectral radius 1\.000"):
        parse_machine(raw, "m.yaml")


def test_plant_that_the_controller_cannot_hold_is_refused(tmp_path, raw, root, capsys):
    """Z's gains diverge with ten times its inertia: in a machine file's plant: and with --plant."""
    raw["plant"] = {"axes": {"Z": {"inertia_scale": 10.0}}}
    with pytest.raises(MachineFileError, match=r"plant.axes.Z.inertia_scale: the machine's closed "
                                               r"loop of axis Z on this plant \(J × 10") as exc:
        parse_machine(raw, "m.yaml")
    assert exc.value.value == 10.0
    raw["plant"]["axes"]["Z"]["inertia_scale"] = 5.0
    assert parse_machine(raw, "m.yaml").plant.axes[2].inertia_scale == 5.0
    p = tmp_path / "p.yaml"
    p.write_text("plant:\n  axes:\n    Z:\n      inertia_scale: 10.0\n")
    load_plant(p)                     # alone, a plant file knows no controller
    err = refused(capsys, ["evaluate", root / "samples" / "circle3d_ref.csv", "--machine",
                           root / "machines" / "mill.yaml", "--plant", p, "--no-figures",
                           "-o", tmp_path])
    assert f"{p}: plant.axes.Z.inertia_scale: " in err and "(got 10.0)" in err
    assert not list(tmp_path.glob("*.json"))


# --------------------------------------------------------------------------- item 5: YAML
BOMB = ('a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
        + "".join(f"{c}: &{c} [{','.join(['*' + p] * 9)}]\n"
                  for p, c in zip("abcdefgh", "bcdefghi")))


@pytest.mark.parametrize("where", ["name", "travel_mm"])
def test_alias_bomb_is_refused_at_once(tmp_path, mill_text, part, capsys, where):
    """Issue 16 item 5: `moves` hung and the main job reached 6 GB formatting the expansion."""
    if where == "name":
        text = BOMB + mill_text.replace("name: mill", "name: *i", 1)
    else:
        text = BOMB + mill_text.replace("travel_mm: [-150.0, 150.0]", "travel_mm: *i", 1)
    m = tmp_path / "m.yaml"
    m.write_text(text)
    t0 = time.perf_counter()
    err = refused(capsys, [part, "--machine", m])
    assert time.perf_counter() - t0 < 5.0
    assert f"{m}: line 1, column 4: YAML anchors and aliases" in err and len(err) < 300


def test_anchors_and_aliases_are_refused_in_plant_files(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("plant:\n  axes:\n    X: &x {inertia_scale: 1.1}\n    Y: *x\n")
    with pytest.raises(MachineFileError, match="line 3, column 8: YAML anchors and aliases"):
        load_plant(p)
    p.write_text("base: &b {inertia_scale: 1.1}\nplant:\n  axes:\n    X:\n      <<: *b\n")
    with pytest.raises(MachineFileError, match="anchors and aliases"):
        load_plant(p)
    p.write_text("plant:\n  axes:\n    X:\n      <<: {inertia_scale: 1.1}\n")
    with pytest.raises(MachineFileError, match=r"line 4, column 7: YAML merge keys \(<<\)"):
        load_plant(p)


def test_duplicate_keys_are_refused(tmp_path, mill_text, part, capsys):
    """Issue 16 item 5: the last of two equal keys silently won."""
    old = "      Kp_rad_per_mm_s: 50.00    # rad/(mm·s)\n"
    assert old in mill_text
    text = mill_text.replace(old, old + "      Kp_rad_per_mm_s: 500.0\n", 1)
    first = text[:text.index(old)].count("\n") + 1
    m = tmp_path / "m.yaml"
    m.write_text(text)
    err = refused(capsys, moves(m, part))
    assert (f"line {first + 1}, column 7: key 'Kp_rad_per_mm_s' appears twice (first on line "
            f"{first})") in err
    p = tmp_path / "p.yaml"
    p.write_text("plant:\n  seed: 1\n  seed: 2\n")
    with pytest.raises(MachineFileError, match="line 3, column 3: key 'seed' appears twice"):
        load_plant(p)


def test_dev_zero_pipes_and_folders_are_refused_without_reading(tmp_path, part, capsys):
    t0 = time.perf_counter()
    err = refused(capsys, moves("/dev/zero", part))
    assert "/dev/zero: cannot read machine file: not a regular file" in err
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)                   # nobody writes: opening it for reading would block
    assert "not a regular file" in refused(capsys, moves(fifo, part))
    assert "not a regular file" in refused(capsys, moves(tmp_path, part))
    with pytest.raises(MachineFileError, match="plant file: not a regular file"):
        load_plant("/dev/zero")
    assert time.perf_counter() - t0 < 10.0


def test_oversized_file_is_refused(tmp_path, mill_text, part, capsys):
    m = tmp_path / "m.yaml"
    m.write_text(mill_text + "#" * MAX_FILE_BYTES + "\n")
    err = refused(capsys, moves(m, part))
    assert f"more than the limit of {MAX_FILE_BYTES} bytes" in err


def test_deep_nesting_and_node_count_are_bounded(tmp_path, part, capsys):
    m = tmp_path / "m.yaml"
    m.write_text("name: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nested more than 20 deep" in refused(capsys, moves(m, part))
    m.write_text("name: [" + ",".join(["1"] * 20000) + "]\n")
    assert "more than 10000 YAML values" in refused(capsys, moves(m, part))


def test_floats_without_a_dot_are_numbers(tmp_path, mill_text):
    """YAML 1.1 reads ``1e-3`` as text; machine files mean the number (YAML 1.2)."""
    m = tmp_path / "m.yaml"
    m.write_text(mill_text.replace("sample_period_s: 0.001", "sample_period_s: 1e-3", 1)
                 .replace("jerk_max_mm_s3: 2000.0", "jerk_max_mm_s3: 2E+3", 1))
    machine = load_machine(m)
    assert machine.sample_period_s == 0.001 and machine.motion.jerk_max_mm_s3 == 2000.0


def test_long_values_are_cut_in_messages(raw):
    raw["axes"]["X"]["limits"]["travel_mm"] = list(range(5000))
    with pytest.raises(MachineFileError) as exc:
        parse_machine(raw, "m.yaml")
    assert len(str(exc.value)) < 400 and "characters)" in str(exc.value)


@pytest.mark.parametrize("text,match", [
    ("name: 2001-13-45\n", "line 1, column 7: cannot read '2001-13-45' as timestamp"),
    ("name: !!float abc\n", "line 1, column 7: cannot read 'abc' as float"),
    ("name: !!int 9x\n", "line 1, column 7: cannot read '9x' as int"),
    ("name: a\x01b\n", "not valid YAML: unacceptable character #x0001"),
])
def test_values_yaml_cannot_construct_are_refused_with_their_place(tmp_path, part, capsys,
                                                                    text, match):
    """PyYAML raises a bare ValueError for these (a traceback at the command line)."""
    m = tmp_path / "m.yaml"
    m.write_text(text)
    assert match in refused(capsys, moves(m, part))

"""Parameters, expressions and O-word control flow: hand-worked values, and rs274 on random
programs (LinuxCNC's interpreter is the reference for what they mean)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from postproc.canon import MoveKind
from postproc.errors import GCodeError
from postproc.interp.frontend import parse_program
from tests.support.rs274 import compare, rs274_path, run_rs274


def xs(text: str) -> list[float]:
    return parse_program("G21 G90 F100\n" + text).end_mm[:, 0].tolist()


def error_of(text: str) -> GCodeError:
    with pytest.raises(GCodeError) as exc:
        parse_program(text, source="p.ngc")
    return exc.value


# ------------------------------------------------------------------ expressions, by hand
@pytest.mark.parametrize("expr, value", [
    ("1 + 2 * 3 - 4 / 2", 5.0),
    ("2 ** 3 ** 2", 64.0),                 # left to right, as rs274
    ("2 - 3 - 4", -5.0),
    ("16 / 4 / 2", 2.0),
    ("7 MOD 3", 1.0), ("-7 MOD 3", 2.0), ("7 MOD -3", 1.0),
    ("ROUND[2.5]", 3.0), ("ROUND[-2.5]", -3.0), ("FIX[-2.5]", -3.0), ("FUP[-2.5]", -2.0),
    ("SIN[30]", 0.5), ("COS[60]", 0.5), ("TAN[45]", 1.0), ("ATAN[1]/[-1]", 135.0),
    ("ASIN[1]", 90.0), ("ACOS[0]", 90.0), ("SQRT[16]", 4.0), ("ABS[-3]", 3.0),
    ("ATAN[0]/[-0]", 180.0), ("ATAN[ABS[-0]]/[-0]", -180.0),   # rs274: ABS keeps -0
    ("EXP[1]", math.e), ("LN[EXP[2]]", 2.0),
    ("1 LT 2", 1.0), ("2 LE 1", 0.0), ("1 EQ 1", 1.0), ("1 NE 1", 0.0), ("2 GT 1", 1.0),
    ("1 GE 2", 0.0), ("1 GT 0 + 1", 0.0),  # + binds tighter than GT
    ("1 AND 0", 0.0), ("0 OR 2", 1.0), ("1 XOR 1", 0.0), ("3 EQ 3 AND 1", 1.0),
    ("-[1 + 1]", -2.0), ("[[1]]", 1.0), ("1.5e", None),
])
def test_expression_values(expr, value):
    if value is None:
        assert "operator" in str(error_of(f"G1 X[{expr}] F1\n"))
        return
    assert xs(f"G1 X[{expr}]\n") == [pytest.approx(value, abs=1e-12)]


def test_parameter_settings_take_effect_after_the_line():
    assert xs("#3 = 15\n#3 = 6 G1 X#3\nG1 X#3\n") == [15.0, 6.0]


def test_numbered_named_indirect_and_global_parameters():
    assert xs("#1 = 2\n#2 = 7\nG1 X##1\nG1 X#[1 + 1]\n#<Depth Cut> = 3\nG1 X#<depthcut>\n"
              "G1 X-#<DEPTH CUT>\n") == [7.0, 7.0, 3.0, -3.0]


def test_system_parameters_read_the_state():
    text = "G21 G90 G55 F100\nG1 X3 Y4\nG1 X#5420 Y[#5221 + #5220]\n"
    p = parse_program(text)
    assert p.end_mm[-1].tolist() == [3.0, 2.0, 0.0]      # G55 is system 2, offsets zero


def test_setting_a_system_parameter_is_refused():
    err = error_of("#5221 = 3\n")
    assert (err.line, err.col) == (1, 1) and "G10" in err.message


def test_block_delete_skips_the_settings_of_the_line():
    p = parse_program("G21 F100\n#1 = 1\n/#1 = 2\nG1 X#1\n", block_delete=True)
    assert p.end_mm[:, 0].tolist() == [1.0]
    p = parse_program("G21 F100\n#1 = 1\n/#1 = 2\nG1 X#1\n")
    assert p.end_mm[:, 0].tolist() == [2.0]


@pytest.mark.parametrize("text, line, col, phrase", [
    ("G21 F1\nG1 X[1/0]\n", 2, 7, "division by zero"),
    ("G21 F1\nG1 X#<nope>\n", 2, 5, "not defined"),
    ("G21 F1\nG1 X[SQRT[-4]]\n", 2, 6, "SQRT"),
    ("G21 F1\nG1 X[1 + 2\n", 2, 11, "']'"),
    ("G21 F1\nG1 X[COSX[1]]\n", 2, 6, "unknown function"),
    ("G21 F1\nG1 X#0\n", 2, 5, "parameter number"),
    ("G21 F1\nG1 X[1] X[2]\n", 2, 9, "twice"),                # the interpreter's column
    ("G21\no1 while [1]\nG0 X1\no1 endwhile\n", 2, 1, "endless loop"),
    ("G21\no1 sub\no1 call\no1 endsub\no1 call\n", 3, 1, "deeper"),
    ("G21\no1 if [1]\nG0 X1\n", 2, 1, "never closed"),
    ("G21\no1 if [1]\no2 endif\n", 3, 1, "without its o2 if"),
    ("G21\no1 break\n", 2, 1, "outside a loop"),
    ("G21\no<x> call\n", 2, 1, "SUBROUTINE_PATH"),
    ("G21\no1 frobnicate\n", 2, 4, "unknown O-word keyword"),
    ("G21\no1 sub\no2 sub\no2 endsub\no1 endsub\n", 3, 1, "inside another subroutine"),
    ("G21\no1 return\n", 2, 1, "outside subroutine"),
])
def test_refusals_name_line_and_column(text, line, col, phrase, monkeypatch):
    import postproc.interp.gcode_interp as gi

    monkeypatch.setattr(gi, "MAX_EXECUTED_LINES", 10_000)
    err = error_of(text)
    assert (err.line, err.col) == (line, col), str(err)
    assert phrase in err.message


# ------------------------------------------------------------------ control flow, by hand
def test_if_elseif_else_takes_one_branch():
    prog = ("#1 = {v}\no1 if [#1 EQ 1]\nG1 X1\no1 elseif [#1 EQ 2]\nG1 X2\no1 elseif [#1 EQ 3]"
            "\nG1 X3\no1 else\nG1 X4\no1 endif\nG1 X9\n")
    for v, x in ((1, 1.0), (2, 2.0), (3, 3.0), (7, 4.0)):
        assert xs(prog.format(v=v)) == [x, 9.0]
    assert xs("o1 if [0]\nG1 X1\no1 endif\nG1 X9\n") == [9.0]


def test_loops_repeat_while_do_break_continue():
    assert xs("o1 repeat [3]\nG91 G1 X1\no1 endrepeat\n") == [1.0, 2.0, 3.0]
    assert xs("o1 repeat [0]\nG1 X1\no1 endrepeat\nG1 X5\n") == [5.0]
    assert xs("#1=0\no1 while [#1 LT 2]\n#1=[#1+1]\nG1 X#1\no1 endwhile\n") == [1.0, 2.0]
    assert xs("#1=5\no1 do\nG1 X#1\n#1=[#1+1]\no1 while [#1 LT 3]\n") == [5.0]   # once
    assert xs("#1=0\no1 while [1]\n#1=[#1+1]\no2 if [#1 EQ 2]\no1 continue\no2 endif\n"
              "o3 if [#1 GT 3]\no1 break\no3 endif\nG1 X#1\no1 endwhile\n") == [1.0, 3.0]


def test_subroutine_arguments_locals_return_value_and_lines():
    text = ("G21 F100\n"                                   # 1
            "#1 = 42\n"                                    # 2
            "#<keep> = 7\n"                                # 3
            "o<hole> sub\n"                                # 4
            "  #<keep> = [#1 + #2]\n"                      # 5: a local of the call
            "  G1 X#<keep>\n"                              # 6
            "o<hole> endsub [#1 * 10]\n"                   # 7
            "o<hole> call [1] [2]\n"                       # 8
            "G1 X#1 Y#<_value>\n"                          # 9
            "G1 X#<keep>\n")                               # 10
    p = parse_program(text)
    assert p.end_mm[:, :2].tolist() == [[3.0, 0.0], [42.0, 10.0], [7.0, 10.0]]
    assert p.line.tolist() == [6, 9, 10]
    assert p.call_line.tolist() == [8, 9, 10]
    assert p.first_motion_line == 8


def test_nested_calls_name_the_outermost_call_line():
    text = ("G21 F100\no1 sub\nG1 X#1\no1 endsub\no2 sub\no1 call [#1 + 1]\nG1 Y#1\n"
            "o2 endsub\no2 call [5]\no1 call [9]\n")
    p = parse_program(text)
    assert p.end_mm[:, :2].tolist() == [[6.0, 0.0], [6.0, 5.0], [9.0, 5.0]]
    assert p.line.tolist() == [3, 7, 3]
    assert p.call_line.tolist() == [9, 9, 10]


# ------------------------------------------------------------------ against rs274
needs_rs274 = pytest.mark.skipif(rs274_path() is None, reason="rs274 (LinuxCNC) not installed")

_leaf = st.one_of(
    st.integers(-20, 20).map(str),
    st.floats(-50, 50, allow_nan=False).map(lambda v: f"{v:.3f}"),
    st.sampled_from(["#1", "#2", "#<a>", "#<_g>", "##3"]))


def _expr(children):
    binop = st.sampled_from(["+", "-", "*", "/", "MOD", "**", "EQ", "NE", "GT", "GE", "LT",
                             "LE", "AND", "OR", "XOR"])
    return st.one_of(
        st.tuples(children, binop, children).map(lambda t: f"[{t[0]} {t[1]} {t[2]}]"),
        st.tuples(st.sampled_from(["ABS", "COS", "SIN", "FIX", "FUP", "ROUND"]),
                  children).map(lambda t: f"{t[0]}[{t[1]}]"),
        st.tuples(children, children).map(lambda t: f"ATAN[{t[0]}]/[{t[1]}]"),
        children.map(lambda c: f"-{c}"))


expressions = st.recursive(_leaf, _expr, max_leaves=6)


@st.composite
def programs(draw):
    """Random programs of parameter settings, expression words, branches, loops and calls."""
    lines = ["G21 G90 G17 F500", "#1 = 1.5", "#2 = -2", "#3 = 1", "#<a> = 3", "#<_g> = 0.5",
             "o9 sub", "  G1 X[#1 + #2] Y#2", "  #<_g> = [#<_g> + 1]", "o9 endsub"]
    for k in range(draw(st.integers(1, 6))):
        e1, e2 = draw(expressions), draw(expressions)
        kind = draw(st.sampled_from(["move", "set", "if", "while", "repeat", "call"]))
        if kind == "move":
            lines.append(f"G1 X{e1} Y{e2}")
        elif kind == "set":
            lines.append(f"#{draw(st.sampled_from(['1', '2', '<a>', '<_g>']))} = {e1}")
        elif kind == "if":
            lines += [f"o{k}0 if [{e1} GT 0]", f"G0 X{e2}", f"o{k}0 else", "G0 Y#<a>",
                      f"o{k}0 endif"]
        elif kind == "while":
            lines += [f"#4 = 0", f"o{k}1 while [#4 LT {draw(st.integers(0, 3))}]",
                      f"G1 Z[#4 - {e1}]", "#4 = [#4 + 1]", f"o{k}1 endwhile"]
        elif kind == "repeat":
            lines += [f"o{k}2 repeat [{draw(st.integers(0, 3))}]", f"G0 X{e1}",
                      f"o{k}2 endrepeat"]
        else:
            lines.append(f"o9 call [{e1}] [{e2}]")
    lines.append("G0 X#<_g> Y#<a> Z#3")
    lines.append("M2")
    return "\n".join(lines) + "\n"


@needs_rs274
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs())
def test_random_programs_match_rs274(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("p") / "p.ngc"
    path.write_text(text)
    ref = run_rs274(path)
    refused = ref.returncode != 0 and ref.error is not None
    try:
        ours = parse_program(text, source=str(path))
    except GCodeError as exc:
        # rs274 refuses it too (division by zero, 0 ** -1, a negative to a fraction ...),
        # or it is beyond postproc's own bound on numbers (1e10), which rs274 does not have
        assert refused or "out of range" in exc.message, (
            f"we refused what rs274 ran: {exc}\n{text}")
        return
    assert not refused, f"rs274 refused what we ran: {ref.error}\n{text}"
    assert compare(ours, ref.moves, tol_mm=2e-4) == [], text


@needs_rs274
def test_the_cam_style_programs_use_what_this_file_tests():
    """The programs in tests/gcode written in the style of PyCAM (#1= heights), Estlcam
    (o100 sub) and CAMotics (named parameters, while) are compared with rs274 by
    tests/interp/test_rs274_compare.py; here, that they really use parameters and subroutines."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "gcode"
    pycam = parse_program((root / "pycam_params.ngc").read_text())
    assert pycam.end_mm[:, 2].min() == pytest.approx(-2.6)
    est = parse_program((root / "estlcam_sub.ngc").read_text())
    assert (est.call_line != est.line).sum() >= 8
    cam = parse_program((root / "camotics_expr.nc").read_text())
    assert (cam.kind == MoveKind.ARC).sum() == 4
    assert np.isfinite(cam.end_mm).all()


@pytest.mark.parametrize("text", [
    "#1 = " + "9" * 400 + "\n",
    "G1 X[" + "9" * 400 + "] F1\n",
    "#[" + "9" * 400 + "] = 1\n",
    "G1 X[ROUND[10 ** 300 * 10 ** 300]] F1\n",
    "G1 X[FIX[[10 ** 300 * 10 ** 300] - [10 ** 300 * 10 ** 300]]] F1\n",   # inf - inf
    "o1 repeat [" + "9" * 400 + "]\nG0 X1\no1 endrepeat\n",
    "G1 X[EXP[1000]] F1\n",
    "#<a> = [2 ** 2000]\n",
])
def test_overflowing_values_are_refused_with_a_column(text):
    err = error_of(text)
    assert err.line == 1 and err.col is not None
    assert "too large" in err.message


def test_a_loop_that_runs_too_long_is_refused_not_run_out_of_memory(monkeypatch):
    import postproc.interp.gcode_interp as gi

    monkeypatch.setattr(gi, "MAX_MOVES", 1000)
    err = error_of("o1 repeat [100000]\nG0 X1\no1 endrepeat\n")
    assert "more than 1000 moves" in err.message

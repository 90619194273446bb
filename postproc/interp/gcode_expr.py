"""Parameters and ``[...]`` expressions, read the way LinuxCNC's rs274ngc reads them.

A line that uses them (``#1 = 2``, ``G1 X[#1 * 2] Z-#<depth>``) is read here instead of by
the fast lexer (:mod:`postproc.interp.gcode_lexer`): every word's value is evaluated when
the line is read, with the parameter values from *before* the line; the line's parameter
settings take effect after the whole line has been read (LinuxCNC manual, "G-code
overview: parameters": ``#3=6 G1 X#3`` moves to the old #3).

Grammar (LinuxCNC's ``read_real_value`` / ``read_real_expression``), spaces ignored,
letters in any case:

* value: a number, ``-value`` / ``+value``, ``[expression]``, ``#`` reference, or a
  function ``NAME[expression]`` (ABS ACOS ASIN COS EXP FIX FUP LN ROUND SIN SQRT TAN, in
  degrees), ``ATAN[y]/[x]``, ``EXISTS[#<name>]``;
* reference: ``#<number or value>`` (numbered, ``##1`` indirect, ``#[1+2]``) or
  ``#<name>`` (named; a leading ``_`` makes it global, otherwise it is local to the
  subroutine call);
* binary operators, by precedence, each level left to right: ``**``; ``*`` ``/`` ``MOD``;
  ``+`` ``-``; ``EQ NE GT GE LT LE``; ``AND OR XOR``. Comparisons and logic give 1 or 0;
  ``MOD`` is never negative (``-7 MOD 3`` = 2), ``ROUND`` rounds half away from zero.
  (Checked against ``rs274 -g`` in tests/interp/test_frontend_params.py.)
"""

from __future__ import annotations

import math
import re

from postproc.errors import GCodeError

# Numbered parameters are 1-5602 (LinuxCNC's RS274NGC_MAX_PARAMETERS); programs set 1-5160:
# 5161 and above hold the machine's stored positions and offsets, which postproc takes
# from the machine file (read-only here).
NUMBERED_MAX = 5602
SYSTEM_FIRST = 5161
LOCAL_NUMBERED = 30              # #1-#30 are the arguments of a subroutine call

_NUMBER_RE = re.compile(r"(?:\d+\.?\d*|\.\d+)")
_NAME_RE = re.compile(r"[A-Z]+")
_BINARY = (("**", 6), ("*", 5), ("/", 5), ("MOD", 5), ("+", 4), ("-", 4),
           ("EQ", 3), ("NE", 3), ("GT", 3), ("GE", 3), ("LT", 3), ("LE", 3),
           ("AND", 2), ("OR", 2), ("XOR", 2))
_UNARY = frozenset(("ABS", "ACOS", "ASIN", "ATAN", "COS", "EXP", "FIX", "FUP", "LN", "ROUND",
                    "SIN", "SQRT", "TAN", "EXISTS"))


class Parameters:
    """Numbered and named parameters, with the scopes of subroutine calls.

    ``numbered`` maps 1..5399 to values (0 when never set); named parameters are
    ``globals`` (``_name``) or in the innermost call's ``locals``. ``system`` reads the
    interpreter's state for the read-only system parameters (5161 and above).
    """

    def __init__(self, system=None):
        self.numbered: dict[int, float] = {}
        self.globals: dict[str, float] = {}
        self.locals: list[dict[str, float]] = [{}]
        self.system = system

    def get_numbered(self, n: int) -> float:
        if n >= SYSTEM_FIRST and self.system is not None:
            v = self.system(n)
            if v is not None:
                return v
        return self.numbered.get(n, 0.0)

    def get_named(self, name: str) -> float | None:
        if name.startswith("_"):
            return self.globals.get(name)
        return self.locals[-1].get(name)

    def set_named(self, name: str, value: float) -> None:
        (self.globals if name.startswith("_") else self.locals[-1])[name] = value


class LineReader:
    """Reads one line's text (comments already blanked, spaces removed, upper case).

    ``read_words`` returns the words ``(letter, value)`` and the parameter settings
    ``(key, value)``, key an ``int`` (numbered) or ``str`` (named).
    """

    def __init__(self, text: str, params: Parameters, source: str, lineno: int,
                 raw_columns: list[int]):
        self.s = text
        self.i = 0
        self.p = params
        self.source = source
        self.lineno = lineno
        self.cols = raw_columns          # column in the raw line of each character of s

    # -------------------------------------------------------------- errors
    def error(self, message: str, at: int | None = None) -> GCodeError:
        i = self.i if at is None else at
        col = self.cols[i] if i < len(self.cols) else (self.cols[-1] + 1 if self.cols else 1)
        return GCodeError(message, self.source, self.lineno, col)

    def peek(self) -> str:
        return self.s[self.i] if self.i < len(self.s) else ""

    def expect(self, ch: str, what: str) -> None:
        if self.peek() != ch:
            found = self.peek() or "end of line"
            raise self.error(f"expected '{ch}' {what}, found {found!r}")
        self.i += 1

    # -------------------------------------------------------------- line
    def read_words(self):
        words: list[tuple[str, float]] = []
        settings: list[tuple[int | str, float]] = []
        self.word_cols: list[int] = []
        n = len(self.s)
        while self.i < n:
            c = self.s[self.i]
            start = self.i
            if c == "#":
                self.i += 1
                key = self.reference_key()
                self.expect("=", "after the parameter of a parameter setting (#1=2)")
                settings.append((key, self.value()))
                if isinstance(key, int) and not 1 <= key < SYSTEM_FIRST:
                    raise self.error(f"parameter #{key} cannot be set: programs set #1-"
                                     f"#{SYSTEM_FIRST - 1} (the stored positions and offsets "
                                     "above come from the machine file; use G10 L2/L20)",
                                     start)
            elif "A" <= c <= "Z":
                self.i += 1
                self.word_cols.append(self.cols[start])
                words.append((c, self.value()))
            else:
                raise self.error(f"unexpected character {c!r}; G-code words are a letter "
                                 "followed by a number or [expression]")
        return words, settings

    # -------------------------------------------------------------- values
    def value(self) -> float:
        c = self.peek()
        if c == "[":
            self.i += 1
            v = self.expression()
            self.expect("]", "to close the expression")
            return v
        if c == "#":
            self.i += 1
            return self.reference_value()
        if c == "-" or c == "+":
            self.i += 1
            v = self.value()
            return -v if c == "-" else v
        if "A" <= c <= "Z":
            return self.finite(self.function(), start=self.i)
        m = _NUMBER_RE.match(self.s, self.i)
        if not m:
            found = c or "end of line"
            raise self.error(f"a number, #parameter or [expression] is missing here (found "
                             f"{found!r})")
        start, self.i = self.i, m.end()
        return self.finite(float(m.group()), start)

    def finite(self, v: float, start: int) -> float:
        """``v``, or a GCodeError if it is not a finite number (a 400-digit number, an
        overflow): no infinity or NaN gets into a word or a parameter."""
        if v - v != 0.0:
            raise self.error("the value is too large (it is not a finite number); check the "
                             "number or the expression", start)
        return v

    def reference_key(self) -> int | str:
        """After '#': the parameter's key (number or name)."""
        start = self.i
        if self.peek() == "<":
            j = self.s.find(">", self.i + 1)
            if j < 0:
                raise self.error("named parameter '#<' is not closed with '>'")
            name = self.s[self.i + 1:j].lower()
            if not name:
                raise self.error("empty parameter name '#<>'")
            self.i = j + 1
            return name
        v = self.value()
        n = int(round(v))
        if abs(v - n) > 1e-6 or not 1 <= n <= NUMBERED_MAX:
            raise self.error(f"parameter number {v:g} is not a whole number in 1-"
                             f"{NUMBERED_MAX}", start - 1)
        return n

    def reference_value(self) -> float:
        start = self.i
        key = self.reference_key()
        if isinstance(key, int):
            return self.p.get_numbered(key)
        v = self.p.get_named(key)
        if v is None:
            raise self.error(f"named parameter #<{key}> is not defined; set it first "
                             f"(#<{key}> = ...)", start - 1)
        return v

    def function(self) -> float:
        start = self.i
        m = _NAME_RE.match(self.s, self.i)
        name = m.group()
        fn = next((f for f in sorted(_UNARY, key=len, reverse=True) if name.startswith(f)),
                  None)
        if fn is None or self.s[self.i + len(fn):self.i + len(fn) + 1] != "[":
            raise self.error(f"unknown function or misplaced letter {name[:8]!r} in a value; "
                             "functions are ABS ACOS ASIN ATAN COS EXISTS EXP FIX FUP LN ROUND "
                             "SIN SQRT TAN, followed by [ ]")
        self.i += len(fn) + 1
        if fn == "EXISTS":
            self.expect("#", "in EXISTS[#<name>]")
            key = self.reference_key()
            self.expect("]", "to close EXISTS[")
            if isinstance(key, int):
                return 1.0
            return 0.0 if self.p.get_named(key) is None else 1.0
        arg = self.expression()
        self.expect("]", f"to close {fn}[")
        if fn == "ATAN":
            self.expect("/", "in ATAN[y]/[x]")
            self.expect("[", "in ATAN[y]/[x]")
            x = self.expression()
            self.expect("]", "to close ATAN[y]/[x]")
            return math.degrees(math.atan2(arg, x))
        return _unary(fn, arg, lambda msg: self.error(msg, start))

    def expression(self) -> float:
        """Inside '[' ... ']': operands and binary operators by precedence."""
        start = self.i
        return self.finite(self._expression(), start)

    def _expression(self) -> float:
        values = [self.value()]
        ops: list[tuple[str, int, int]] = []
        while True:
            op = self.operator()
            if op is None:
                break
            name, prec, at = op
            while ops and ops[-1][1] >= prec:
                o = ops.pop()
                b = values.pop()
                values.append(self.binary(o, values.pop(), b))
            ops.append(op)
            values.append(self.value())
        while ops:
            o = ops.pop()
            b = values.pop()
            values.append(self.binary(o, values.pop(), b))
        return values[0]

    def operator(self):
        if self.peek() in ("]", ""):
            return None
        for name, prec in _BINARY:
            if self.s.startswith(name, self.i):
                at = self.i
                self.i += len(name)
                return name, prec, at
        raise self.error(f"expected an operator (+ - * / ** MOD EQ NE GT GE LT LE AND OR XOR) "
                         f"or ']', found {self.peek()!r}")

    def binary(self, op, a: float, b: float) -> float:
        name, _, at = op
        return self.finite(self._binary(name, at, a, b), at)

    def _binary(self, name: str, at: int, a: float, b: float) -> float:
        if name == "**":
            if a < 0 and b != int(b):
                raise self.error(f"{a:g} ** {b:g}: a negative number to a fractional power",
                                 at)
            if a == 0 and b < 0:
                raise self.error("0 ** a negative power (division by zero)", at)
            try:
                return math.pow(a, b)
            except OverflowError:
                raise self.error(f"{a:g} ** {b:g} is too large", at) from None
        if name == "*":
            return a * b
        if name == "/":
            if b == 0:
                raise self.error("division by zero in the expression", at)
            return a / b
        if name == "MOD":
            if b == 0:
                raise self.error("MOD by zero in the expression", at)
            r = math.fmod(a, b)
            return r + abs(b) if r < 0 else r
        if name == "+":
            return a + b
        if name == "-":
            return a - b
        if name == "EQ":
            return float(a == b)
        if name == "NE":
            return float(a != b)
        if name == "GT":
            return float(a > b)
        if name == "GE":
            return float(a >= b)
        if name == "LT":
            return float(a < b)
        if name == "LE":
            return float(a <= b)
        if name == "AND":
            return float(a != 0 and b != 0)
        if name == "OR":
            return float(a != 0 or b != 0)
        return float((a != 0) != (b != 0))     # XOR


def _unary(fn: str, x: float, error) -> float:
    if fn == "ABS":
        # LinuxCNC's execute_unary negates only x < 0, so -0 stays -0 (and ATAN of it keeps
        # its sign: rs274 gives ATAN[ABS[-0]]/[-1] = -180)
        return -x if x < 0.0 else x
    if fn in ("ACOS", "ASIN"):
        if not -1.0 <= x <= 1.0:
            raise error(f"{fn}[{x:g}]: the argument must be in -1..1")
        return math.degrees(math.acos(x) if fn == "ACOS" else math.asin(x))
    if fn == "COS":
        return math.cos(math.radians(x))
    if fn == "SIN":
        return math.sin(math.radians(x))
    if fn == "TAN":
        return math.tan(math.radians(x))
    if fn == "EXP":
        try:
            return math.exp(x)
        except OverflowError:
            raise error(f"EXP[{x:g}] is too large") from None
    if fn == "LN":
        if x <= 0:
            raise error(f"LN[{x:g}]: the argument must be positive")
        return math.log(x)
    if fn == "SQRT":
        if x < 0:
            raise error(f"SQRT[{x:g}]: the argument must not be negative")
        return math.sqrt(x)
    if fn == "FIX":
        return float(math.floor(x))
    if fn == "FUP":
        return float(math.ceil(x))
    return float(math.floor(x + 0.5) if x >= 0 else -math.floor(-x + 0.5))   # ROUND


def squeeze(raw: str) -> tuple[str, list[int]]:
    """``raw`` (comments blanked) without spaces, upper case, and each kept character's
    1-based column in ``raw``."""
    chars = []
    cols = []
    for k, c in enumerate(raw):
        if c not in " \t\r\n\f\v":
            chars.append(c)
            cols.append(k + 1)
    return "".join(chars).upper(), cols

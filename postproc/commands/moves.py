"""Print the canonical moves of a G-code program as JSON Lines.

One object per move, positions in mm, machine coordinates (work offsets, G92 and tool
length applied), "n" the source line:

    {"n": 12, "type": "feed", "end": [x, y, z], "feed_mm_min": 1000.0}
    {"n": 13, "type": "arc", "end": [...], "feed_mm_min": 600.0,
     "center": [x, y, z], "plane": "XY", "cw": true, "turns": 1}
    {"n": 14, "type": "dwell", "seconds": 0.5}
    {"n": 2, "type": "rapid", "end": [x, y, z]}

A move made inside a subroutine has "n" its line in the subroutine and "call" the line
of the (outermost) ``o.. call`` in the main program. Warnings of the G-code dialect
(``file:line: ...``) go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys

# The front end (numpy) is imported in the functions below: `postproc --help` lists this
# command without loading it.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("program", help="G-code program (.nc, .ngc, .tap ...)")
    parser.add_argument("--machine", "-m", help="machine file (YAML) with the set-up: work "
                        "offsets, G28/G30 positions, tool lengths; default: all zero")
    parser.add_argument("--block-delete", action="store_true",
                        help="skip lines that start with '/' (block delete switch on)")


def _num(x: float) -> float:
    # 1 nm is far below any machine's resolution; rounding keeps the output readable
    v = round(float(x), 6)
    return 0.0 if v == 0 else v


def move_records(program):
    """The JSON-ready dicts of a Program's moves, in order."""
    from postproc.canon import MoveKind, Plane

    plane_names = {int(Plane.XY): "XY", int(Plane.ZX): "ZX", int(Plane.YZ): "YZ"}
    kinds = program.kind
    for i in range(len(program)):
        k = int(kinds[i])
        n = int(program.line[i])
        call = int(program.call_line[i])
        head = {"n": n} if call == n else {"n": n, "call": call}
        if k == MoveKind.DWELL:
            yield {**head, "type": "dwell", "seconds": _num(program.dwell_s[i])}
            continue
        end = [_num(v) for v in program.end_mm[i]]
        if k == MoveKind.RAPID:
            yield {**head, "type": "rapid", "end": end}
            continue
        rec = {**head, "type": "feed" if k == MoveKind.FEED else "arc", "end": end,
               "feed_mm_min": _num(program.feed_mm_s[i] * 60.0)}
        if k == MoveKind.ARC:
            rec["center"] = [_num(v) for v in program.center_mm[i]]
            rec["plane"] = plane_names[int(program.plane[i])]
            rec["cw"] = bool(program.cw[i])
            rec["turns"] = int(program.turns[i])
        yield rec


def run(args: argparse.Namespace) -> int:
    from postproc.config import load_machine
    from postproc.interp.frontend import read_program
    from postproc.progress import warn

    # the set-up only: the loop check (which builds the drive model, numba and scipy, ~1 s
    # of start-up) runs in the commands that step the drive
    machine = load_machine(args.machine, check_loops=False) if args.machine else None
    program = read_program(args.program, machine, block_delete=args.block_delete)
    # build the whole text first: an error never leaves half an output behind
    text = "".join(json.dumps(rec, separators=(", ", ": ")) + "\n"
                   for rec in move_records(program))
    for warning in program.warnings:
        warn(warning)
    sys.stdout.write(text)
    return 0

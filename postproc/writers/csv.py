"""The generic table: ``<stem>.uc.csv``, one row per control period.

Format (comma-separated, one header line, ``\\n`` line ends)::

    t_s,line,x_ref_mm,y_ref_mm,z_ref_mm,uc_x_V,uc_y_V,uc_z_V
    0.000000,0,20.000000000,0.000000000,0.000000000,0.000000000,0.000000000,0.000000000

* ``t_s`` — time of sample k, k·T_s (s), 0 at the reference's first sample;
* ``line`` — source line of the G-code block in force (0 where unknown);
* ``x_ref_mm .. z_ref_mm`` — the axis references R(k) (mm, machine coordinates);
* ``uc_x_V .. uc_z_V`` — the compensation u_c(k) (V) to add to each axis' control signal
  at sample k (the paper's Fig. 1 injection point, eq. 6).

Positions are printed to 1 nm and voltages to 1 nV (9 decimals), far below any DAC's
resolution, so the file is the Compensation to the precision that matters.

Options (``controller.csv``): none.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from postproc.canon import Compensation
from postproc.config import Machine
from postproc.writers._common import check_compensation
from postproc.writers._options import Option, read_options

NAME = "csv"
OPTIONS: dict[str, Option] = {}
HEADER = "t_s,line,x_ref_mm,y_ref_mm,z_ref_mm,uc_x_V,uc_y_V,uc_z_V"
#: Rows formatted at a time.
BLOCK_ROWS = 50_000


def describe() -> str:
    """One line for ``--help`` and the report."""
    return "generic table <stem>.uc.csv: t_s, line, R (mm) and u_c (V) per axis, one row per period"


def write(comp: Compensation, machine: Machine, out_dir: Path, stem: str,
          program_path: Path | None, options: dict[str, Any]) -> list[Path]:
    """Write ``<stem>.uc.csv`` into ``out_dir``.

    Parameters
    ----------
    comp : Compensation
        u_c_V (N, 3) and its reference (N samples).
    machine : Machine
    out_dir : Path
        The staging folder (the caller moves the files into place).
    stem : str
        Base name of the outputs.
    program_path : Path or None
        Unused: the table does not depend on the program text.
    options : dict
        ``controller.csv`` (no keys accepted).

    Returns
    -------
    list of Path
        The one file written.
    """
    read_options(NAME, options, OPTIONS, machine.source)
    n = check_compensation(comp)
    ref = comp.reference
    path = Path(out_dir) / f"{stem}.uc.csv"
    fmt = ["%.6f", "%d"] + ["%.9f"] * 6
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(HEADER + "\n")
        # block by block: the whole (N, 8) table would be 64 bytes a sample, and savetxt
        # formats row by row anyway, so the text is the same
        for lo in range(0, n, BLOCK_ROWS):
            hi = min(lo + BLOCK_ROWS, n)
            table = np.empty((hi - lo, 8))
            table[:, 0] = ref.t_s[lo:hi]
            table[:, 1] = ref.line[lo:hi]
            table[:, 2:5] = ref.position_mm[lo:hi]
            table[:, 5:8] = comp.u_c_V[lo:hi]
            np.savetxt(f, table, fmt=fmt, delimiter=",")
    return [path]

"""A table run on the virtual CNC, logged as the machine's logger would log it.

Stands in for the shop floor in tests and ``benchmarks/refine.py``: the reference with a
rest before and after it (a logger runs longer than the program), the table played
``shift_s`` late against the motion (linear interpolation; a player's timing jitter), a
plant with its own noise seed, and the log in the run-log format
(:mod:`postproc.identify.log`): commanded position, measured (fed-back) position, the
DAC's output and the u_c applied.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from postproc.canon import Reference
from postproc.config import Machine, Plant
from postproc.identify.log import IdentLog
from postproc.plant.simulator import PlantResponse, simulate


def plant_log(reference: Reference, machine: Machine, plant: Plant, u_c_V: np.ndarray,
              t_s: np.ndarray, source: str) -> tuple[IdentLog, PlantResponse]:
    """Play ``u_c_V`` (N, 3) V on the plant along ``reference`` and log it as a drive would.

    The one place a virtual-CNC run becomes a run log: ``cmd_mm`` the reference, ``meas_mm``
    the plant's measured position, ``u_V`` its DAC output u_a, ``uc_V`` the u_c applied,
    stamped ``t_s`` (N,) s. Returns the log and the plant's response.
    """
    r = simulate(reference, machine, plant, u_c_V=u_c_V)
    log = IdentLog(t_s=t_s, cmd_mm=reference.position_mm, meas_mm=r.measured_mm, u_V=r.u_a_V,
                   present=np.ones(3, dtype=bool), sample_period_s=reference.sample_period_s,
                   source=source, uc_V=r.u_c_V)
    return log, r


@dataclass(frozen=True)
class VirtualRun:
    """A logged virtual-CNC run: the log, and what the log cannot see.

    Attributes
    ----------
    log : IdentLog
        M = lead + N + tail rows.
    error_um : (N, 3) ndarray
        The true tracking error R − P of the table (not the measured one), at the
        reference's samples, µm.
    lead : int
        Log rows before the reference's first sample.
    """

    log: IdentLog
    error_um: np.ndarray
    lead: int


def run_table(reference: Reference, machine: Machine, plant: Plant, table_uc_V: np.ndarray,
              *, shift_s: float = 0.0, seed: int | None = None, lead: int = 0,
              tail: int = 0, source: str = "virtual run") -> VirtualRun:
    """Run a table on the virtual CNC and log it.

    Parameters
    ----------
    reference : Reference
        R(k), (N, 3) mm.
    machine : Machine
    plant : Plant
    table_uc_V : (N, 3) ndarray
        The table; played ``shift_s`` late (negative: early), zero outside it.
    shift_s : float
    seed : int, optional
        The plant's noise seed for this run (default: the plant file's).
    lead, tail : int
        Rest samples logged before and after the reference.
    source : str
        The log's name.

    Returns
    -------
    VirtualRun
    """
    R = np.asarray(reference.position_mm, dtype=float)
    n = R.shape[0]
    Ts = reference.sample_period_s
    ext = np.concatenate([np.repeat(R[:1], lead, axis=0), R, np.repeat(R[-1:], tail, axis=0)])
    m = ext.shape[0]
    t = np.arange(m) * Ts
    ref = Reference(t_s=t, position_mm=ext, line=np.zeros(m, dtype=np.int64),
                    sample_period_s=Ts, source=reference.source)
    x = np.arange(m) - lead - shift_s / Ts            # table sample played at row i
    k = np.arange(n, dtype=float)
    uc = np.column_stack([np.interp(x, k, table_uc_V[:, j], left=0.0, right=0.0)
                          for j in range(3)])
    p = plant if seed is None else replace(plant, seed=seed)
    log, r = plant_log(ref, machine, p, uc, t, source)
    return VirtualRun(log=log, error_um=r.error_um[lead:lead + n].copy(), lead=lead)

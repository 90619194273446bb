"""What one refine leaves for the next: ``<stem>.refine.npz`` (the measured guard's memory).

The only truth a shop has about a table is the error its run measured. So refine keeps,
with the tables it writes, per axis and per stretch of motion (a chunk of
:func:`postproc.nmpfp.compensate.split_at_rests`; the whole axis without long rests):

* the *anchor*: the table of the best run measured so far on that stretch, and that run's
  measured max |R − P| there;
* the *trial fraction* f: the table written is anchor + f·d, d the learning step last
  taken from the anchor (1: a full step; 0: the anchor itself, held).

The next refine, given a log of the table written, compares the log's measured max per
stretch with the anchor's (:func:`postproc.refine.learn.refine`): a stretch that got worse
goes back half way to the anchor (f halves: a backtracking line search across runs,
until f < MIN_FRACTION, then the anchor is held); one that did not becomes the anchor and
learns again from the new log.

Arrays (N = reference samples; read with ``np.load``, no pickle):

* ``references_mm`` (N, 3) — R(k) the tables are on, mm;
* ``table_u_c_V`` (N, 3) — the table written with this history (what the next logs play), V;
* ``anchor_u_c_V`` (N, 3) — per stretch the anchor's table, V;
* ``anchor_max_um`` (N, 3) — per sample its stretch's measured max in the anchor's run, µm
  (NaN: none measured yet, on axes that do not move);
* ``trial_fraction`` (N, 3) — per sample its stretch's f;
* ``iteration`` () — how many refines led to the table (1 for the first).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postproc.errors import InputError

#: Arrays of the file, in the order of the module docstring.
FIELDS = ("references_mm", "table_u_c_V", "anchor_u_c_V", "anchor_max_um", "trial_fraction")
#: Below this trial fraction a stretch stops backtracking and holds its anchor.
MIN_FRACTION = 0.125


@dataclass(frozen=True)
class History:
    """The measured guard's memory (module docstring); arrays (N, 3)."""

    references_mm: np.ndarray
    table_u_c_V: np.ndarray
    anchor_u_c_V: np.ndarray
    anchor_max_um: np.ndarray
    trial_fraction: np.ndarray
    iteration: int

    def __post_init__(self) -> None:
        shape = np.shape(self.references_mm)
        for f in FIELDS:
            if np.shape(getattr(self, f)) != shape or len(shape) != 2 or shape[1] != 3:
                raise InputError(f"refine history: {f} has shape {np.shape(getattr(self, f))}, "
                                 f"references_mm {shape}: must all be (N, 3)")


def history_name(stem: str) -> str:
    """The history's file name next to the tables of ``stem``."""
    return f"{stem}.refine.npz"


def read_history(path: str | Path) -> History:
    """Read a ``<stem>.refine.npz``.

    Raises
    ------
    InputError
        Unreadable, an array missing, shapes that differ or values not finite where
        they must be.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as d:
            missing = [f for f in (*FIELDS, "iteration") if f not in d.files]
            arrays = {f: np.asarray(d[f], dtype=float) for f in FIELDS if f not in missing}
            iteration = None if missing else int(d["iteration"])
    except FileNotFoundError:
        raise InputError(f"{path}: --history: no such file") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: --history: cannot read it as .npz: {exc}") from None
    if missing:
        raise InputError(f"{path}: --history: not a refine history (no array '{missing[0]}')")
    try:
        h = History(iteration=iteration, **arrays)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    for f in ("references_mm", "table_u_c_V", "anchor_u_c_V", "trial_fraction"):
        if not np.all(np.isfinite(arrays[f])):
            raise InputError(f"{path}: --history: {f} is not finite everywhere")
    return h


def history_producer(history: History, stem: str):
    """A producer ``(staging_dir) -> [path]`` for :func:`postproc.outputs.write_outputs`:
    the history is written with the tables, in the same all-or-nothing set."""
    def produce(staging: Path) -> list[Path]:
        path = staging / history_name(stem)
        np.savez_compressed(path, iteration=np.int64(history.iteration),
                            **{f: np.asarray(getattr(history, f), dtype=float) for f in FIELDS})
        return [path]
    produce.__name__ = "refine history"
    return produce

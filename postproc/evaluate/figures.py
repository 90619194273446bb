"""The report's figures (PNG), drawn into the folder they are given.

``postproc evaluate``: ``<stem>.tracking.png`` (Fig. 8), ``<stem>.compensation.png``
(Fig. 9), ``<stem>.contour.png`` (Fig. 10), ``<stem>.path.png`` (the path with the
error magnified), ``<stem>.sweep-<name>.png`` (Figs. 12-13); for a G-code input the
stem is ``<program stem>.evaluate``. The main job: ``<stem>.report.png``
(:func:`plot_report`). The folder is a staging folder of
:func:`postproc.outputs.write_set`, which moves the files into place.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from postproc.canon import Reference
from postproc.evaluate.methods import label as _label
from postproc.evaluate.metrics import AXES

def write_figures(out_dir: Path, stem: str, reference: Reference, runs: Mapping,
                  sweep_runs: Mapping | None = None, magnify: float = 200.0) -> list[Path]:
    """Write the report's PNG figures.

    Parameters
    ----------
    out_dir : Path
        Where to draw them (a staging folder).
    stem : str
        File-name stem of the input.
    reference : Reference
    runs : mapping name -> :class:`postproc.evaluate.methods.Run`
    sweep_runs : mapping (sweep, factor, name) -> Run, optional
    magnify : float
        Factor applied to the deviation from the path in the path figure.

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = reference.t_s
    written: list[Path] = []

    def finish(fig, name: str) -> None:
        fig.tight_layout()
        path = Path(out_dir) / f"{stem}.{name}.png"
        try:
            fig.savefig(path, dpi=110, format="png")
        finally:
            plt.close(fig)
        written.append(path)

    # Fig. 8: tracking error per axis, one curve per method, max |e| in the legend
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for j, a in enumerate(AXES):
        for name, run in runs.items():
            e = run.response.error_um[:, j]
            axs[j].plot(t, e, lw=0.8, label=f"{_label(name)} (max {np.max(np.abs(e)):.1f})")
        axs[j].set_ylabel(f"{a} error (µm)")
        axs[j].legend(fontsize=7, loc="upper right")
        axs[j].grid(alpha=0.3)
    axs[-1].set_xlabel("t (s)")
    finish(fig, "tracking")

    # Fig. 9: the compensation signals
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for j, a in enumerate(AXES):
        for name, run in runs.items():
            if name != "none":
                axs[j].plot(t, run.response.u_c_V[:, j], lw=0.8, label=_label(name))
        axs[j].set_ylabel(f"{a} u_c (V)")
        axs[j].grid(alpha=0.3)
        if len(runs) > 1:
            axs[j].legend(fontsize=7, loc="upper right")
    axs[-1].set_xlabel("t (s)")
    finish(fig, "compensation")

    # Fig. 10: contour error
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for name, run in runs.items():
        ax.plot(t, run.contour_um, lw=0.8,
                label=f"{_label(name)} (max {np.max(run.contour_um):.1f})")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("contour error (µm)")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    finish(fig, "contour")

    # The path with the deviation magnified (XY plane, Z as colour would hide the error)
    fig, ax = plt.subplots(figsize=(7, 7))
    R = reference.position_mm
    ax.plot(R[:, 0], R[:, 1], "k-", lw=1.0, label="programmed path")
    for name, run in runs.items():
        P = R + magnify * (run.response.position_mm - R)
        ax.plot(P[:, 0], P[:, 1], lw=0.7, label=_label(name))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    ax.set_title(f"actual path, deviation × {magnify:g}")
    ax.legend(fontsize=7)
    finish(fig, "path")

    # Figs. 12-13: each sweep, tracking error per axis for each believed factor
    if sweep_runs:
        sweeps = sorted({k[0] for k in sweep_runs})
        for sweep in sweeps:
            keys = [k for k in sweep_runs if k[0] == sweep]
            # what a method believes does not change P-PI alone: draw it once
            first_none = next((k for k in keys if k[2] == "none"), None)
            keys = [k for k in keys if k[2] != "none" or k == first_none]
            fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
            for j, a in enumerate(AXES):
                for k in keys:
                    e = sweep_runs[k].response.error_um[:, j]
                    tag = "" if k[2] == "none" else f" × {k[1]:g}"
                    axs[j].plot(t, e, lw=0.8,
                                label=f"{_label(k[2])}{tag} (max {np.max(np.abs(e)):.1f})")
                axs[j].set_ylabel(f"{a} error (µm)")
                axs[j].legend(fontsize=6, loc="upper right")
                axs[j].grid(alpha=0.3)
            axs[-1].set_xlabel("t (s)")
            finish(fig, f"sweep-{sweep}")
    return written


#: Columns of the main job's figure over which a long series is drawn as its envelope: about
#: two per pixel of its 9 inches at 110 dpi.
ENVELOPE_BINS = 2000


def envelope(t_s: np.ndarray, y: np.ndarray, bins: int = ENVELOPE_BINS):
    """A series to draw, reduced to its min and max over ``bins`` equal runs of samples.

    Drawn at a figure's resolution the envelope looks as the whole series does (every
    extreme stays, at the start time of its run), and matplotlib holds O(bins) points
    instead of copies of every sample (an hour at 1 kHz: 3.6 M points a curve).

    Parameters
    ----------
    t_s, y : (N,) ndarray
    bins : int

    Returns
    -------
    (t_s, y) : (M,) ndarrays
        The series itself when N <= 2·bins; else M = 2·bins + 1: per run its min then its
        max at the run's first time, and the last sample.
    """
    n = y.shape[0]
    if n <= 2 * bins:
        return t_s, y
    starts = np.linspace(0, n - 1, bins + 1).astype(np.int64)[:-1]
    t_out = np.empty(2 * bins + 1)
    y_out = np.empty(2 * bins + 1)
    t_out[:-1] = np.repeat(t_s[starts], 2)
    y_out[:-1:2] = np.minimum.reduceat(y, starts)
    y_out[1:-1:2] = np.maximum.reduceat(y, starts)
    t_out[-1], y_out[-1] = t_s[-1], y[-1]
    return t_out, y_out


#: The main job's figure's margins (fractions of its 9 x 9 inches): room for the y labels
#: and tick labels of up to five characters, the x label and the title.
REPORT_MARGINS = dict(left=0.09, right=0.98, bottom=0.055, top=0.955, hspace=0.08)


@dataclass(frozen=True)
class ReportFigure:
    """What the main job's figure draws, reduced to its resolution (:func:`envelope`).

    ``error_none_um``, ``error_comp_um``, ``u_c_V``: per axis a pair (t_s, values) of
    (M,) arrays; ``title``. Small whatever the part's length: it can be sent to a worker.
    """

    error_none_um: tuple
    error_comp_um: tuple
    u_c_V: tuple
    title: str


def report_figure(comp) -> ReportFigure:
    """The main job's figure of ``comp`` (``error_none_um``, ``error_comp_um``, ``u_c_V``,
    all (N, 3)), ready to :func:`render_report`."""
    t = comp.reference.t_s

    def series(table):
        return tuple(envelope(t, table[:, j]) for j in range(len(AXES)))

    return ReportFigure(series(comp.error_none_um), series(comp.error_comp_um),
                        series(comp.u_c_V),
                        f"{Path(comp.reference.source).name}: predicted tracking errors "
                        "(nominal model)")


def render_report(fig_data: ReportFigure) -> bytes:
    """The PNG of the main job's figure: tracking error per axis with/without u_c, and u_c."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    for j, a in enumerate(AXES):
        axs[j].plot(*fig_data.error_none_um[j], lw=0.8, label=f"{_label('none')} (none)")
        axs[j].plot(*fig_data.error_comp_um[j], lw=0.8, label=_label("nmpfp"))
        axs[j].set_ylabel(f"{a} error (µm)")
        axs[j].grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    for j, a in enumerate(AXES):
        axs[3].plot(*fig_data.u_c_V[j], lw=0.8, label=a)
    axs[3].set_ylabel("u_c (V)")
    axs[3].set_xlabel("t (s)")
    axs[3].legend(loc="upper right", fontsize=8)
    axs[3].grid(alpha=0.3)
    fig.suptitle(fig_data.title)
    # fixed margins, not tight_layout: its extra drawing pass was a quarter of the figure's
    # time, and the labels' extents do not change from part to part
    fig.subplots_adjust(**REPORT_MARGINS)
    png = io.BytesIO()
    try:
        fig.savefig(png, dpi=110, format="png")
    finally:
        plt.close(fig)
    return png.getvalue()


def plot_report(comp, path: Path) -> None:
    """Write the main job's figure of ``comp`` (:func:`report_figure`) to the PNG ``path``."""
    Path(path).write_bytes(render_report(report_figure(comp)))

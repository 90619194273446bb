"""The report's files as one producer of an output set (:func:`postproc.outputs.write_set`)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from postproc.evaluate.format import format_report
from postproc.evaluate.report import Report
from postproc.outputs import Producer, json_text


def report_producer(report: Report | Callable[[], Report], name: str,
                    figures: Callable[[Path], Sequence[Path]] | None = None) -> Producer:
    """Write ``<name>.md``, the figures, and ``<name>.json`` last (its name is renamed last).

    Parameters
    ----------
    report : Report, or a callable that returns it
        Called when the producer runs, i.e. after the set's earlier producers (the main
        job finishes its report, the spread's runs, while its writers write).
    name : str
        File name without extension, e.g. ``part.report``.
    figures : callable ``(folder) -> list of Path``, optional
        Draws the PNG figures into the staging folder it is given.
    """
    def produce(staging: Path) -> list[Path]:
        rep = report() if callable(report) else report
        md = staging / f"{name}.md"
        md.write_text(format_report(rep, "markdown"), encoding="utf-8")
        files = [md]
        if figures is not None:
            files += list(figures(staging))
        js = staging / f"{name}.json"
        js.write_text(json_text(rep.to_dict()), encoding="utf-8")
        return files + [js]
    produce.__name__ = f"report {name}"
    return produce

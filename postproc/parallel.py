"""Where the main job's tasks run: in this process, a local process pool, or a Dask cluster.

The optimiser's (axis, chunk) tasks and the batch command's programs are submitted to one
``concurrent.futures.Executor``; :func:`open_executor` is the one place that chooses it:

* ``scheduler`` given: a ``dask.distributed`` cluster, through its ``concurrent.futures``
  executor (``Client(address).get_executor()``; optional extra ``postproc[dask]``);
* else ``jobs`` > 1: a ``ProcessPoolExecutor`` of ``jobs`` workers;
* else ``None``: the caller runs its tasks in this process, in order.

Results never depend on the choice (each task is a pure function of its inputs and the
results are put back in submission order).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import sys
from typing import Iterator

from postproc.errors import InputError


class LocalPool(cf.ProcessPoolExecutor):
    """The local process pool; ``plots_loaded``: its workers start with matplotlib imported.

    They are forked from this process, after the pool is made: what this process had
    imported by then, they have. The main job gives its figure to such a worker
    (:func:`postproc.commands.run.figure_in_worker`), and draws it itself otherwise.
    """

    def __init__(self, max_workers: int):
        super().__init__(max_workers=max_workers)
        self.plots_loaded = "matplotlib.pyplot" in sys.modules


#: Seconds to wait for a Dask scheduler before refusing its address.
SCHEDULER_TIMEOUT_S = 10.0


def default_jobs() -> int:
    """Worker count when ``--jobs`` is not given: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:          # not on Linux
        return max(1, os.cpu_count() or 1)


def check_jobs(jobs: int) -> int:
    """``jobs``, refused with a clear message below 1."""
    if jobs < 1:
        raise InputError(f"--jobs: must be at least 1 (got {jobs})")
    return jobs


@contextlib.contextmanager
def open_executor(jobs: int = 1, scheduler: str | None = None) -> Iterator[cf.Executor | None]:
    """The executor the main job's tasks run on, closed on exit.

    Parameters
    ----------
    jobs : int
        Local worker processes (ignored with ``scheduler``); 1: ``None`` is yielded.
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler, e.g. ``tcp://10.0.0.5:8786``.

    Yields
    ------
    concurrent.futures.Executor or None
    """
    check_jobs(jobs)
    if scheduler is None:
        if jobs == 1:
            yield None
            return
        with LocalPool(jobs) as ex:
            yield ex
        return
    try:
        import distributed
    except ImportError:
        raise InputError("--scheduler: needs dask.distributed; install the extra with "
                         "pip install 'postproc[dask]'") from None
    try:
        client = distributed.Client(scheduler, timeout=SCHEDULER_TIMEOUT_S,
                                    set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise InputError(f"--scheduler: cannot connect to the Dask scheduler at {scheduler!r} "
                         f"({exc})") from None
    try:
        ex = client.get_executor()
        try:
            yield ex
        finally:
            ex.shutdown(wait=True)
    finally:
        client.close()

"""Start-up of the command line: `postproc --help` and `postproc moves` import none of the
heavy packages (the wall time itself is benchmarks/startup.py's: it depends on the load),
and the top-level options reach the command that uses them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from postproc.cli import main

ROOT = Path(__file__).resolve().parents[2]

HEAVY = ("scipy", "numba", "cvxpy", "matplotlib", "clarabel", "piqp", "daqp", "distributed")


def _imported_after(args: list[str]) -> set[str]:
    code = ("import sys, contextlib, io\nfrom postproc.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), "
            "contextlib.redirect_stderr(io.StringIO()):\n"
            f"    code = main({args!r})\n"
            "assert code == 0, code\n"
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    proc = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT)},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return set(proc.stdout.split())


@pytest.mark.parametrize("args", [["--help"], ["moves", str(ROOT / "samples" / "fan.nc")],
                                  ["moves", str(ROOT / "samples" / "fan.nc"), "--machine",
                                   str(ROOT / "machines" / "mill.yaml")],
                                  ["moves", "--help"], ["run", "--help"], ["batch", "--help"]])
def test_light_commands_import_no_heavy_package(args):
    imported = _imported_after(args)
    assert not imported & set(HEAVY), sorted(imported & set(HEAVY))
    if args[0] == "--help":
        assert "numpy" not in imported


def test_scheduler_is_refused_for_a_command_that_does_not_use_it(capsys):
    code = main(["--scheduler", "tcp://127.0.0.1:1", "moves", str(ROOT / "samples" / "fan.nc")])
    assert code == 2
    assert "--scheduler: only for batch, run, not moves" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["before", "after"])
def test_an_unreachable_scheduler_is_exit_2_naming_it(part, root, tmp_path, capsys, where,
                                                      monkeypatch):
    pytest.importorskip("distributed")     # the optional extra, not our code
    import postproc.parallel
    monkeypatch.setattr(postproc.parallel, "SCHEDULER_TIMEOUT_S", 1.0)
    job = [str(part), "--machine", str(root / "machines" / "mill.yaml"), "-o", str(tmp_path / "o")]
    opt = ["--scheduler", "tcp://127.0.0.1:9"]
    code = main(opt + job if where == "before" else job + opt)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'" in err
    assert not (tmp_path / "o").exists()         # nothing written


def test_jobs_below_one_is_exit_2(part, root, capsys):
    code = main([str(part), "--machine", str(root / "machines" / "mill.yaml"), "--jobs", "0"])
    assert code == 2
    assert "--jobs: must be at least 1 (got 0)" in capsys.readouterr().err


def test_jobs_defaults_to_the_cores():
    from postproc.parallel import default_jobs
    assert default_jobs() == len(os.sched_getaffinity(0))


def test_xdist_workers_share_the_cores_so_default_pools_do_not_oversubscribe():
    from conftest import share_cores
    assert share_cores(None, 1, [0, 1]) is None                 # not under xdist
    assert share_cores("gw0", 2, [0, 1]) == {0} and share_cores("gw1", 2, [0, 1]) == {1}
    assert share_cores("gw1", 2, [0, 1, 2, 3]) == {1, 3}
    assert share_cores("gw4", 3, [0, 1]) == {0}                  # more workers than cores
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if worker:                                                  # this very worker's share
        assert len(os.sched_getaffinity(0)) <= max(1, -(-os.cpu_count() // count))

"""Start-up time of the command line: `postproc --help` and `postproc moves PROGRAM`.

Wall time of a fresh interpreter running the command (subprocess, best of N, so the
figure is the machine's, not its load's), and the modules that were imported.
Target (issue 17): < 0.3 s for both (``moves`` also with ``--machine``: the set-up only). The reference rows are a bare `python -c pass` and
`import numpy` (the floor of ``moves``, whose front end holds the program in numpy arrays).
Byte code is cached in a temporary folder (PYTHONPYCACHEPREFIX, one warm-up run), as it
is for an installed package, even where PYTHONDONTWRITEBYTECODE is set.

    PYTHONPATH=. python benchmarks/startup.py [--repeat N] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("scipy", "numba", "cvxpy", "matplotlib", "clarabel")
TARGET_S = 0.3
_CACHE = tempfile.mkdtemp(prefix="postproc-startup-")
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
ENV.update(PYTHONPATH=str(ROOT), PYTHONPYCACHEPREFIX=_CACHE)


def best_of(cmd: list[str], repeat: int) -> float:
    env = ENV
    best = float("inf")
    subprocess.run(cmd, env=env, check=True, capture_output=True)   # warm-up: byte code
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - t0)
    return best


def heavy_modules(args: list[str]) -> list[str]:
    code = ("import sys, contextlib, io\nfrom postproc.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), "
            "contextlib.redirect_stderr(io.StringIO()):\n"
            f"    main({args!r})\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], env=ENV, check=True,
                         capture_output=True, text=True).stdout
    return out.split()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs per command (best is kept)")
    ap.add_argument("--smoke", action="store_true", help="two runs per command")
    a = ap.parse_args()
    repeat = 2 if a.smoke else a.repeat
    program = str(ROOT / "samples" / "fan.nc")     # 11 lines: the time is start-up
    machine = str(ROOT / "machines" / "mill.yaml")
    # the floor of `moves`: its front end holds the program in numpy arrays
    rows = [("python -c pass", [sys.executable, "-c", "pass"], None),
            ("python -c import numpy", [sys.executable, "-c", "import numpy"], None),
            ("postproc --help", [sys.executable, "-m", "postproc", "--help"], ["--help"]),
            ("postproc moves fan.nc", [sys.executable, "-m", "postproc", "moves", program],
             ["moves", program]),
            ("moves fan.nc --machine", [sys.executable, "-m", "postproc", "moves", program,
                                        "--machine", machine],
             ["moves", program, "--machine", machine])]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of {repeat}")
    base = None
    for name, cmd, cli_args in rows:
        t = best_of(cmd, repeat)
        base = t if base is None else base
        heavy = heavy_modules(cli_args) if cli_args is not None else []
        verdict = "" if cli_args is None else (" ok" if t < TARGET_S else
                                               f" ABOVE the {TARGET_S} s target")
        print(f"{name:22s} {t:6.3f} s  ({t / base:4.1f}x bare python){verdict}; "
              f"heavy modules imported: {', '.join(heavy) or 'none'}")
    shutil.rmtree(_CACHE, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

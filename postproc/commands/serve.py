"""Stay resident, so that every later postproc command starts warm.

    postproc serve --machine M [--idle-timeout S]

Imports the main job's modules and runs it once on a short built-in program with the
machine file ``M`` (loading every compiled kernel), then serves commands on a Unix socket
(``$POSTPROC_SERVER``, else ``$XDG_RUNTIME_DIR/postproc/serve.sock``, else
``/tmp/postproc-<uid>/serve.sock``) until SIGTERM, Ctrl-C or ``S`` seconds without a
command. While it runs, ``postproc ...`` from the same user and the same installation is
run in a child forked from it (:mod:`postproc.serve`): the same outputs, messages and exit
codes as a fresh process, a second or so sooner. ``POSTPROC_NO_SERVER=1`` bypasses it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from postproc.errors import InputError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--machine", type=Path, required=True,
                   help="machine file (YAML) of the warm-up job; commands may use any other")
    p.add_argument("--idle-timeout", type=float, default=None, metavar="S",
                   help="stop after S seconds without a command (default: never)")
    p.add_argument("--quiet", action="store_true", help="no log on stderr")


def run(args: argparse.Namespace) -> int:
    from postproc.serve import ServeError, claim, serve, socket_path, warm_up

    if args.idle_timeout is not None and not args.idle_timeout > 0:
        raise InputError(f"--idle-timeout: must be > 0 s (got {args.idle_timeout})")

    def log(text: str) -> None:
        if not args.quiet:
            print(f"postproc serve {time.strftime('%H:%M:%S')}: {text}", file=sys.stderr,
                  flush=True)

    path = socket_path()
    try:
        claim(path)         # before the warm-up: a taken socket is said at once
    except ServeError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(f"{path}: {exc.strerror or exc}") from None
    log(f"warm-up on {args.machine}: {warm_up(args.machine):.2f} s")
    try:
        return serve(path, args.idle_timeout, log)
    except ServeError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(f"{path}: {exc.strerror or exc}") from None

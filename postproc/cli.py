"""The ``postproc`` command line.

    postproc PROGRAM --machine M [...]      the main job (G-code in, tables out)
    postproc batch A.nc B.nc --machine M     the main job on many programs, one per worker
    postproc evaluate INPUT --machine M      simulate methods on a reference table or a
                                             program, write a report
    postproc moves PROGRAM [--machine M]     print the canonical moves as JSON Lines
    postproc trajectory PROGRAM --machine M  write the 1 ms reference table
    postproc identify [LOG | --plan] --machine M  identification program / fit of its log
    postproc twincat-table A.nc B.nc ... --machine M  one TwinCAT friction list per axis
    postproc refine PROGRAM --machine M --log RUN  new tables learned from logged runs
    postproc serve --machine M               stay resident: later commands start warm

``--scheduler ADDRESS`` (before or after the command) runs the main job's work on a Dask
cluster. Start-up stays short: every command module imports its heavy dependencies
(numpy, scipy, numba, cvxpy) inside its functions, and only the chosen command's options
are built.

Exit codes: 0 success, 2 bad input (message on stderr, no traceback), 1 internal failure,
130 interrupted (SIGINT, Ctrl-C), 143 terminated (SIGTERM); an interruption leaves no
half-written output (see :mod:`postproc.outputs`) and says so on stderr.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

# The optimiser's subproblems are 100 x 100: BLAS threads only contend (up to 4x slower
# on a loaded machine). Set before numpy is first imported; the user's setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from typing import Callable, Sequence

from postproc import __version__
from postproc.commands import (batch, cam, evaluate, identify, moves, refine, run, serve,
                               trajectory, twincat_table, watch)
from postproc.errors import Interrupted, PostprocError
from postproc.outputs import signals_held
from postproc.progress import end_line

# The explicit registry of sub-commands: name -> module with add_arguments(parser) and
# run(args) -> int. No import-by-string: each module is imported here.
COMMANDS: dict[str, object] = {
    "batch": batch,
    "evaluate": evaluate,
    "identify": identify,
    "moves": moves,
    "refine": refine,
    "run": run,
    "serve": serve,
    "trajectory": trajectory,
    "twincat-table": twincat_table,
    "watch": watch, "cam": cam,
}


#: Commands that run the main job's work and so take ``--scheduler``.
_SCHEDULED = ("batch", "run")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s options are built (all when None, none when "").

    A command's options may need its package (evaluate lists its methods): building only
    the chosen one keeps ``postproc --help`` and ``postproc moves`` from importing the rest.
    """
    parser = argparse.ArgumentParser(
        prog="postproc",
        description="Friction pre-compensation (NMPFP) for CNC programs.")
    parser.add_argument("--version", action="version", version=f"postproc {__version__}")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help=f"{' and '.join(_SCHEDULED)}: run on the dask.distributed "
                             "scheduler at ADDRESS (needs postproc[dask])")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        p = sub.add_parser(name, help=module.__doc__.strip().splitlines()[0],
                           description=module.__doc__)
        if command is None or command == name:
            module.add_arguments(p)
    return parser


def _command_index(argv: list[str]) -> int:
    """Index of the first word after the top-level options (``--scheduler A``)."""
    i = 0
    while i < len(argv) and argv[i].startswith("-"):
        i += 2 if argv[i] == "--scheduler" else 1
    return i


def _raise_interrupted(signum: int, frame) -> None:
    if os.getpid() != _OWNER_PID[0]:     # a forked worker: just stop
        os._exit(128 + signum)
    Interrupted.received.append(signum)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum, signal.Signals(signum).name)


def _exit_late(signum: int, frame) -> None:
    # After the command has finished (outputs complete): say so and exit without unwinding
    # the interpreter's teardown, where a KeyboardInterrupt would end the process by -2.
    try:
        sys.stdout.flush()
    except Exception:
        pass
    os.write(2, f"postproc: interrupted ({signal.Signals(signum).name}) after the command "
                "finished\n".encode())
    os._exit(128 + signum)


def _quiet_unraisable(hook):
    # A signal's exception raised inside a weakref callback or __del__ is swallowed by
    # Python, which prints it as "Exception ignored in ...": the signal is in
    # Interrupted.received and acted upon, so that report is noise.
    def unraisable(info) -> None:
        if not isinstance(info.exc_value, (Interrupted, KeyboardInterrupt)):
            hook(info)
    return unraisable


_OWNER_PID = [os.getpid()]
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def main(argv: Sequence[str] | None = None, *, use_server: bool = True) -> int:
    """Run the command line; returns the exit code.

    Run as the program (``argv`` None), the command runs in a ``postproc serve`` server
    that serves this code when one is listening (:mod:`postproc.serve`; ``use_server``
    False: never, the server's own children), and this process ends with its exit code.

    SIGTERM unwinds like Ctrl-C (outputs half written are removed) and exits 143 with a
    message; Ctrl-C exits 130. Called with ``argv`` (tests, scripts), the caller's signal
    handlers are restored on return. Run as the program (``argv`` None) it does not
    return: it runs the ``atexit`` handlers with a handler that answers a late signal
    with a message and 128 + its number, then ends the process with the exit code. The
    interpreter's own teardown, where Python resets the signal handlers and a late
    Ctrl-C would end the process by -2 without a word, is skipped: every output file is
    closed by then.
    """
    code = None
    if argv is None and use_server and sys.argv[1:2] != ["serve"]:
        from postproc.serve import forward
        code = forward(sys.argv[1:])
    if code is None:
        code = _guarded(argv)
    if argv is None:
        import atexit
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:
                pass
        os._exit(code)
    return code


def _guarded(argv: Sequence[str] | None) -> int:
    as_program = argv is None
    previous = {}
    _OWNER_PID[0] = os.getpid()
    Interrupted.received.clear()
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable(previous_hook)
    try:
        for s in _SIGNALS:
            previous[s] = signal.signal(s, _raise_interrupted)
    except ValueError:          # not the main thread: leave the handlers alone
        previous = {}
    try:
        code = _main(argv)
        Interrupted.raise_if_received()   # its exception was swallowed somewhere: still stop
        return code
    except KeyboardInterrupt:
        return _stopped(signal.SIGINT)
    except Interrupted as exc:
        return _stopped(exc.signum)
    except Exception:
        if not Interrupted.received:
            raise
        # a library turned the signal's exception into an error of its own (pybind11, in
        # matplotlib's drawing, reports it as "incompatible function arguments"): the
        # signal is what stopped the command, and the output set was cleaned up as for it
        return _stopped(Interrupted.received[0])
    finally:
        with signals_held():     # a signal from here on meets the handler installed here
            for s, h in previous.items():
                signal.signal(s, _exit_late if as_program else h)
        Interrupted.received.clear()
        if not as_program:
            sys.unraisablehook = previous_hook


def _stopped(signum: int) -> int:
    """Say that a signal stopped the command; its exit code (130 Ctrl-C, 143 SIGTERM)."""
    end_line()
    if signum == signal.SIGINT:
        print("postproc: interrupted", file=sys.stderr)
    else:
        print(f"postproc: {signal.Signals(signum).name} received: stopped; nothing half "
              "written is left", file=sys.stderr)
    return 128 + signum


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # `postproc part.nc --machine m.yaml`: a first word that is not a command is the program.
    i = _command_index(argv)
    if i < len(argv) and argv[i] not in COMMANDS:
        argv.insert(i, "run")
    parser = build_parser(argv[i] if i < len(argv) else "")   # "": no command's options
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    if args.scheduler is not None and args.command not in _SCHEDULED:
        print(f"postproc: error: --scheduler: only for {', '.join(_SCHEDULED)}, not "
              f"{args.command}", file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] = COMMANDS[args.command].run
    try:
        return int(handler(args) or 0)
    except PostprocError as exc:
        end_line()
        print(f"postproc: error: {exc}", file=sys.stderr)
        return exc.exit_code

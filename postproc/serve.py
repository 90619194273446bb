"""A resident ``postproc``: the command's imports and compiled kernels loaded once.

A fresh ``postproc`` process pays about a second and a half before and around its work:
the imports (numpy, scipy, numba, matplotlib), numba's kernel cache in the process and in
each pool worker, and the first calls' set-up. On a short part that is more than the
work. ``postproc serve`` pays it once: it imports the main job's modules, runs a small
job to load every kernel, and then waits on a Unix socket. Each ``postproc ...`` command
(:func:`forward`, called by :func:`postproc.cli.main` before anything heavy) hands the
server its arguments, working folder, environment, umask and its own stdin, stdout and
stderr (``SCM_RIGHTS``); the server forks a child, which runs the command exactly as a
fresh process would (:func:`postproc.cli.main`) with those files, in its own process
group, and the client exits with the child's exit code. The child is a fresh process for
every purpose that matters: nothing a command does reaches the server or the next command.

* Signals: the client passes SIGINT, SIGHUP and SIGQUIT on to the child's process group
  (the command and its pool workers, as a terminal's Ctrl-C reaches a local run), and
  SIGTERM to the command alone (as ``kill PID`` would), so either cleans up and exits 130
  or 143 as it does locally. A client that dies (``kill -9``) closes its socket; the
  server then sends the command SIGTERM.
* Same code only: the client sends a fingerprint of the code it would run (the package
  files' sizes and times, the interpreter, the installed packages' folders, the
  environment variables libraries read at import). A server whose fingerprint differs
  refuses, and the command runs in its own process as if no server were there, with a
  one-line note on stderr; a server whose own files changed since it started exits after
  refusing, so a supervisor (systemd) restarts it on the new code.
* Same user only: the socket's folder is 0700 and the server checks the peer's uid.
* ``POSTPROC_SERVER=PATH`` sets the socket (client and server); ``POSTPROC_NO_SERVER=1``
  makes the command never use one. Default path: ``$XDG_RUNTIME_DIR/postproc/serve.sock``,
  else ``/tmp/postproc-<uid>/serve.sock``.

The wire: the client sends one frame (4-byte big-endian length, UTF-8 JSON) with its three
file descriptors; the server answers with frames ``{"pid": N}`` (or ``{"refused":
reason}``) and then ``{"exit": code}``.
"""

from __future__ import annotations

import os
import signal
import struct
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import socket

# socket, json and hashlib are imported where they are used: a command with no server
# running pays only for socket_path()'s stat.

#: Environment variables read when a library is imported (thread pools, numba's settings,
#: matplotlib's backend): a server imported under other values would not run the same code.
_IMPORT_ENV_PREFIXES = ("OPENBLAS_", "OMP_", "MKL_", "NUMBA_", "MPL", "PYTHON")
#: Signals the client passes on to the command.
FORWARDED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
#: Longest request frame accepted, bytes (arguments and environment).
MAX_FRAME_BYTES = 1 << 20
#: Seconds a connected client has to send its request.
REQUEST_TIMEOUT_S = 5.0
_HEADER = struct.Struct(">I")


class ServeError(Exception):
    """The server cannot start (its socket is taken, or cannot be made)."""


def socket_path() -> Path:
    """The server's socket: ``$POSTPROC_SERVER``, else in the user's runtime folder."""
    given = os.environ.get("POSTPROC_SERVER")
    if given:
        return Path(given)
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    base = Path(runtime) / "postproc" if runtime else Path(f"/tmp/postproc-{os.getuid()}")
    return base / "serve.sock"


def fingerprint() -> str:
    """What decides which code a command runs here: a server must have the same.

    The package's files (path, size, modification time), the interpreter, the installed
    packages' folders (pip changes their times on every install), and the environment
    variables libraries read at import (:data:`_IMPORT_ENV_PREFIXES`).
    """
    import hashlib
    import site

    h = hashlib.sha256()
    pkg = Path(__file__).resolve().parent
    h.update(f"{os.path.realpath(sys.executable)}\0{sys.version}\0{pkg}\0".encode())
    for root, dirs, files in os.walk(pkg):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith((".py", ".js")):
                st = os.stat(os.path.join(root, name))
                h.update(f"{root}/{name}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
    try:
        sites = [*site.getsitepackages(), site.getusersitepackages()]
    except AttributeError:          # a virtualenv's old site.py
        sites = []
    for d in sites:
        try:
            h.update(f"{d}\0{os.stat(d).st_mtime_ns}\0".encode())
        except OSError:
            pass
    for k in sorted(os.environ):
        if k.startswith(_IMPORT_ENV_PREFIXES) and k not in ("POSTPROC_SERVER",
                                                            "PYTHONPATH"):
            h.update(f"{k}={os.environ[k]}\0".encode())
    return h.hexdigest()


def _frame(obj: dict) -> bytes:
    import json

    data = json.dumps(obj).encode()
    return _HEADER.pack(len(data)) + data


def _read_frame(sock: socket.socket, first: bytes = b"") -> dict | None:
    """One frame from ``sock`` (``first``: bytes already read); None at end of stream."""
    buf = first
    while len(buf) < _HEADER.size:
        chunk = sock.recv(4096)
        if not chunk:
            return None
        buf += chunk
    import json

    (n,) = _HEADER.unpack(buf[:_HEADER.size])
    if n > MAX_FRAME_BYTES:
        raise ValueError(f"frame of {n} bytes")
    buf = buf[_HEADER.size:]
    while len(buf) < n:
        chunk = sock.recv(min(65536, n - len(buf)))
        if not chunk:
            return None
        buf += chunk
    return json.loads(buf[:n].decode())


# -- the client ---------------------------------------------------------------------------

def forward(argv: list[str]) -> int | None:
    """Run the command ``argv`` in the server if one serves this code; its exit code.

    None: no server (no socket, nobody listening, ``POSTPROC_NO_SERVER``), or the server
    refused (other code: a note on stderr); the caller then runs the command itself.
    """
    if os.environ.get("POSTPROC_NO_SERVER"):
        return None
    path = socket_path()
    if not path.exists():
        return None
    import socket

    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(str(path))
    except OSError:                 # a socket file left by a server that is gone
        sock.close()
        return None
    with sock:
        request = {"fingerprint": fingerprint(), "argv": list(argv), "cwd": os.getcwd(),
                   "env": dict(os.environ), "umask": _umask()}
        child: list[int] = []           # the command's process group, once the server says
        early: list[int] = []           # signals that came before it did

        def pass_on(signum, frame) -> None:
            if not child:
                early.append(signum)
                return
            # as a terminal sends them (Ctrl-C, Ctrl-backslash, hang-up): to its group;
            # SIGTERM, as `kill PID` sends it: to the command alone
            try:
                if signum == signal.SIGTERM:
                    os.kill(child[0], signum)
                else:
                    os.killpg(child[0], signum)
            except ProcessLookupError:
                pass

        previous = {s: signal.signal(s, pass_on) for s in FORWARDED_SIGNALS}
        try:
            try:
                socket.send_fds(sock, [_frame(request)], [0, 1, 2])
                answer = _read_frame(sock)
            except OSError:
                answer = None
            if answer is None or "refused" in answer:
                if early:               # stopped before anything ran
                    print("postproc: interrupted", file=sys.stderr)
                    return 128 + early[0]
                if answer is not None:
                    print(f"postproc: the server at {path} {answer['refused']}; running "
                          "here", file=sys.stderr)
                return None
            child.append(int(answer["pid"]))
            for signum in early:
                pass_on(signum, None)
            try:
                end = _read_frame(sock)
            except OSError:
                end = None
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
        if end is None:
            print(f"postproc: error: the server at {path} ended the command without its "
                  "exit status", file=sys.stderr)
            return 1
        return int(end["exit"])


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# -- the server ---------------------------------------------------------------------------

#: A short program with every kind of motion the main job plans (lines, arcs, a plunge, a
#: dwell, rapids): the warm-up loads every kernel and import a job needs.
WARM_UP_PROGRAM = """\
G21 G90 G17
G0 X0 Y0 Z5
G1 Z0 F300
G1 X10 F1200
G2 X20 Y0 I5 J0
G4 P0.2
G1 Y5 Z-1
G3 X10 Y5 I-5 J0
G0 Z5
M2
"""


def warm_up(machine_path: Path) -> float:
    """Run the main job once on :data:`WARM_UP_PROGRAM` in this process; seconds taken.

    Imports the main job's modules (the figure's matplotlib included) and loads every
    compiled kernel, so that the commands forked from here start with them. Jobs 1: no
    pool and no thread is left behind to fork with.
    """
    import tempfile

    from postproc.commands.run import run_job

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="postproc-serve-") as tmp:
        program = Path(tmp) / "warm_up.nc"
        program.write_text(WARM_UP_PROGRAM)
        run_job(program, machine_path, None, Path(tmp) / "out", executor=None, jobs=1,
                quiet=True)
    # and what a command's pool would otherwise load before forking its workers
    from postproc.config import load_machine
    from postproc.drive.model import machine_models
    from postproc.nmpfp.compensate import load_kernels

    machine = load_machine(machine_path)
    load_kernels(machine_models(machine)[0], machine.nmpfp)
    return time.perf_counter() - t0


def claim(path: Path) -> None:
    """Make ``path`` free for a server: its folder this user's and 0700, no server there.

    Raises
    ------
    ServeError
        A server answers at ``path``, or its folder is someone else's or open to others.
    """
    import socket

    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = path.parent.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise ServeError(f"{path.parent}: must be this user's and mode 0700 (it is "
                         f"{st.st_mode & 0o777:o})")
    if path.exists() or path.is_symlink():
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink()            # left by a server that is gone
        else:
            raise ServeError(f"{path}: a server is already running there")
        finally:
            probe.close()


def _bind(path: Path) -> socket.socket:
    """The listening socket at ``path`` (:func:`claim`), readable by this user only."""
    import socket

    claim(path)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    old = os.umask(0o177)
    try:
        sock.bind(str(path))
    finally:
        os.umask(old)
    sock.listen(16)
    return sock


def _peer_uid(conn: socket.socket) -> int:
    import socket

    creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    return struct.unpack("3i", creds)[1]


def _exit_code(status: int) -> int:
    code = os.waitstatus_to_exitcode(status)
    return 128 - code if code < 0 else code


def _run_child(conn: socket.socket, fds: list[int], request: dict, closing: list) -> None:
    """In the forked child: become the command of ``request`` and never return."""

    code = 1
    try:
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD, signal.SIGHUP,
                  signal.SIGQUIT):
            signal.signal(s, signal.SIG_DFL)
        signal.set_wakeup_fd(-1)
        for obj in closing:
            obj.close() if hasattr(obj, "close") else os.close(obj)
        conn.close()
        os.setpgid(0, 0)        # its own group: the client's signals reach it and its workers
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        _reopen_std_streams()
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        os.umask(int(request["umask"]))
        sys.argv = ["postproc", *request["argv"]]
        from postproc import cli

        cli.main(None, use_server=False)    # ends the process with the command's exit code
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        import traceback
        traceback.print_exc()
    finally:
        os._exit(code)


def _reopen_std_streams() -> None:
    """sys.stdin/stdout/stderr on the client's descriptors, buffered as Python's own are."""
    import io

    def text(fd: int, like, **kw):
        return io.TextIOWrapper(io.open(fd, "rb" if fd == 0 else "wb", closefd=False),
                                encoding=getattr(like, "encoding", None) or "utf-8",
                                errors=getattr(like, "errors", None) or "strict", **kw)

    sys.stdin = text(0, sys.stdin)
    sys.stdout = text(1, sys.stdout, line_buffering=os.isatty(1))
    sys.stderr = text(2, sys.stderr, line_buffering=True, write_through=True)


def serve(path: Path, idle_timeout_s: float | None = None, log=None) -> int:
    """Serve commands on the socket ``path`` until SIGTERM/SIGINT or ``idle_timeout_s``.

    Call :func:`warm_up` first. Returns 0. Single-threaded (a process with threads must
    not fork): one ``select`` loop over the listening socket, the clients, and a pipe
    that SIGCHLD wakes.
    """
    import select
    import socket

    log = log or (lambda text: None)
    listener = _bind(path)
    own = fingerprint()
    wake_r, wake_w = os.pipe()
    for fd in (wake_r, wake_w):
        os.set_blocking(fd, False)
    stop: list[int] = []
    children: dict[int, socket.socket] = {}      # pid -> its client's connection
    orphans: set[int] = set()                    # commands whose client went away

    def on_signal(signum, frame) -> None:
        stop.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    previous[signal.SIGCHLD] = signal.signal(signal.SIGCHLD, lambda s, f: None)
    old_wakeup = signal.set_wakeup_fd(wake_w)
    last_active = time.monotonic()
    log(f"serving on {path}")
    try:
        while not stop:
            timeout = None
            if children:
                last_active = time.monotonic()
            elif idle_timeout_s is not None:
                timeout = last_active + idle_timeout_s - time.monotonic()
                if timeout <= 0.0:
                    log("idle: stopping")
                    break
            watched = [c for p, c in children.items() if p not in orphans]
            ready, _, _ = select.select([listener, wake_r, *watched], [], [], timeout)
            if wake_r in ready:
                try:
                    while os.read(wake_r, 512):
                        pass
                except BlockingIOError:
                    pass
            _reap(children, log)
            for pid, conn in list(children.items()):
                if conn in ready and not _alive(conn):
                    # its client went away (it sends nothing after its request): stop it,
                    # once (a second SIGTERM would meet the command's clean-up)
                    orphans.add(pid)
                    try:
                        os.kill(pid, signal.SIGTERM)
                    except ProcessLookupError:
                        pass
            orphans &= children.keys()
            if listener in ready:
                last_active = time.monotonic()
                if _accept(listener, own, children, [listener, wake_r, wake_w], log):
                    log("this server's code changed since it started: stopping")
                    break
    finally:
        for pid in list(children):
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        while children:
            pid, status = os.waitpid(-1, 0)
            conn = children.pop(pid, None)
            if conn is not None:
                _send_exit(conn, _exit_code(status))
        signal.set_wakeup_fd(old_wakeup)
        for s, h in previous.items():
            signal.signal(s, h)
        listener.close()
        os.close(wake_r)
        os.close(wake_w)
        try:
            path.unlink()
        except FileNotFoundError:
            pass
    return 0


def _alive(conn: socket.socket) -> bool:
    """False once the client has closed its end (a readable socket with nothing to read)."""
    import socket

    try:
        return bool(conn.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT))
    except BlockingIOError:
        return True
    except OSError:
        return False


def _send_exit(conn: socket.socket, code: int) -> None:
    try:
        conn.sendall(_frame({"exit": code}))
    except OSError:
        pass
    conn.close()


def _reap(children: dict, log) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        conn = children.pop(pid, None)
        if conn is not None:
            code = _exit_code(status)
            log(f"command {pid} ended: {code}")
            _send_exit(conn, code)


def _accept(listener: socket.socket, own: str, children: dict, closing: list, log) -> bool:
    """Take one client: fork its command, or refuse it. True if this server is stale."""
    import socket

    conn, _ = listener.accept()
    fds: list[int] = []
    try:
        conn.settimeout(REQUEST_TIMEOUT_S)
        if _peer_uid(conn) != os.getuid():
            conn.sendall(_frame({"refused": "serves another user"}))
            return False
        data, fds, _, _ = socket.recv_fds(conn, 65536, 3)
        request = _read_frame(conn, data)
        if request is None or len(fds) != 3:
            raise ValueError("incomplete request")
        if request.get("fingerprint") != own:
            conn.sendall(_frame({"refused": "runs other code (restart `postproc serve`)"}))
            log(f"refused (other code): {' '.join(request.get('argv', []))}")
            return fingerprint() != own
        conn.settimeout(None)
        pid = os.fork()
        if pid == 0:
            _run_child(conn, fds, request, [*closing, *children.values()])
        try:
            os.setpgid(pid, pid)    # also here: the client may signal before the child runs
        except (PermissionError, ProcessLookupError):
            pass
        conn.sendall(_frame({"pid": pid}))
        children[pid] = conn
        conn = None
        log(f"command {pid}: {' '.join(request['argv'])}")
        return False
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log(f"a request failed: {exc}")
        return False
    finally:
        for fd in fds:              # the client's files are the child's alone
            os.close(fd)
        if conn is not None:
            conn.close()

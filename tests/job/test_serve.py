"""`postproc serve`: commands run in a child of a warm server behave as in a fresh process.

One server per module (its warm-up is a main job); each test runs the real command line
(`python -m postproc ...`) as a user would, through the server and, where it compares,
without it (``POSTPROC_NO_SERVER=1``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("serve")

BAD_PROGRAM = "G21 G90\nG1 X10 F600\nG1 X20 Q\n"


def _env(root: Path, sock: Path, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "POSTPROC_NO_SERVER"}
    env.update(PYTHONPATH=str(root), POSTPROC_SERVER=str(sock), **extra)
    return env


def _start_server(root: Path, sock: Path, log: Path, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "postproc", "serve", "--machine",
                             str(root / "machines" / "mill.yaml"), *args],
                            env=_env(root, sock), cwd=root, stdout=subprocess.DEVNULL,
                            stderr=log.open("w"))
    deadline = time.monotonic() + 120
    while "serving on" not in log.read_text():
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() < deadline, "the server did not start"
        time.sleep(0.05)
    return proc


@pytest.fixture(scope="module")
def server(root, tmp_path_factory):
    work = tmp_path_factory.mktemp("serve")
    sock, log = work / "srv" / "serve.sock", work / "server.log"
    proc = _start_server(root, sock, log)
    yield work, sock, log
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 0
    assert not sock.exists()


def _cli(root, sock, args, cwd, **env):
    return subprocess.run([sys.executable, "-m", "postproc", *args], cwd=cwd, text=True,
                          capture_output=True, env=_env(root, sock, **env), timeout=300)


def _commands(log: Path) -> list[str]:
    return [ln.split(": ", 1)[1] for ln in log.read_text().splitlines()
            if ": command " in ln and " ended: " not in ln]


def _untimed(d):
    """A report's JSON without what the clock gave (compute times, latencies)."""
    if isinstance(d, dict):
        return {k: _untimed(v) for k, v in d.items()
                if not any(w in k for w in ("time", "latency"))}
    return d


def _outputs(folder: Path) -> dict[str, bytes]:
    files = {}
    for p in sorted(folder.iterdir()):
        data = p.read_bytes()
        if p.name.endswith(".report.json"):
            data = json.dumps(_untimed(json.loads(data)), sort_keys=True).encode()
        files[p.name] = data
    return files


def test_main_job_through_the_server_writes_what_a_fresh_process_writes(server, root):
    work, sock, log = server
    job = work / "job"
    job.mkdir()
    (job / "fan.nc").write_bytes((root / "samples" / "fan.nc").read_bytes())
    machine = str(root / "machines" / "mill.yaml")
    before = len(_commands(log))
    # relative paths: the child runs in the client's folder
    # --jobs 2: the figure is drawn by a worker of the server's warm pool
    served = _cli(root, sock, ["fan.nc", "--machine", machine, "-o", "served", "--jobs", "2"],
                  job)
    assert served.returncode == 0, served.stderr
    assert len(_commands(log)) == before + 1
    assert "fan.nc --machine" in _commands(log)[-1]
    local = _cli(root, sock, ["fan.nc", "--machine", machine, "-o", "local", "--jobs", "2"],
                 job, POSTPROC_NO_SERVER="1")
    assert local.returncode == 0, local.stderr
    assert len(_commands(log)) == before + 1
    a, b = _outputs(job / "served"), _outputs(job / "local")
    assert sorted(a) == sorted(b) and len(a) >= 4
    for name in a:
        assert a[name] == b[name], name
    # the summary on stdout, but for its compute times
    strip = lambda text: [ln.replace("served/", "local/") for ln in text.splitlines()
                          if "compute time" not in ln]
    assert strip(served.stdout) == strip(local.stdout) and "wrote served/" in served.stdout
    assert oct((job / "served" / "fan.uc.csv").stat().st_mode & 0o777) == "0o644"


def test_bad_input_through_the_server_is_reported_as_without_it(server, root):
    work, sock, log = server
    bad = work / "bad.nc"
    bad.write_text(BAD_PROGRAM)
    args = [str(bad), "--machine", str(root / "machines" / "mill.yaml"), "-o",
            str(work / "bad_out")]
    served = _cli(root, sock, args, work)
    local = _cli(root, sock, args, work, POSTPROC_NO_SERVER="1")
    assert served.returncode == local.returncode == 2
    assert served.stderr == local.stderr and "bad.nc:3" in served.stderr
    assert "Traceback" not in served.stderr
    assert not (work / "bad_out").exists()
    assert bad.read_text() == BAD_PROGRAM
    assert str(bad) in _commands(log)[-1]


def test_stdout_of_a_command_is_the_clients(server, root):
    work, sock, log = server
    args = ["moves", str(root / "samples" / "fan.nc")]
    served = _cli(root, sock, args, work)
    local = _cli(root, sock, args, work, POSTPROC_NO_SERVER="1")
    assert served.returncode == 0 and served.stdout == local.stdout
    assert len(served.stdout.splitlines()) >= 5
    assert ": moves " in _commands(log)[-1]


def _wait_command(log: Path, count: int) -> str:
    deadline = time.monotonic() + 60
    while len(_commands(log)) < count:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    return _commands(log)[-1]


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_reaches_the_command_and_leaves_nothing(server, root, signum, code):
    work, sock, log = server
    out = work / f"interrupted{code}"
    n = len(_commands(log))
    proc = subprocess.Popen([sys.executable, "-m", "postproc",
                             str(root / "samples" / "pocket.nc"), "--machine",
                             str(root / "machines" / "mill.yaml"), "-o", str(out)],
                            cwd=work, env=_env(root, sock), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_command(log, n + 1)
    time.sleep(0.5)                 # inside the optimiser
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert ("postproc: interrupted" if code == 130 else "SIGTERM received") in stderr
    assert "Traceback" not in stderr
    assert not out.exists() or not any(out.iterdir())


def test_a_killed_client_stops_its_command(server, root):
    work, sock, log = server
    n = len(_commands(log))
    proc = subprocess.Popen([sys.executable, "-m", "postproc",
                             str(root / "samples" / "pocket.nc"), "--machine",
                             str(root / "machines" / "mill.yaml"), "-o", str(work / "killed")],
                            cwd=work, env=_env(root, sock), stdout=subprocess.DEVNULL,
                            stderr=(work / "killed.err").open("w"))
    pid = _wait_command(log, n + 1).split(":")[0].split()[-1]
    time.sleep(0.3)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 30
    while f"command {pid} ended: 143" not in log.read_text():
        assert time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)
    assert not (work / "killed").exists() or not any((work / "killed").iterdir())
    # the command's own stderr (the client's file): one SIGTERM, one clean stop
    err = (work / "killed.err").read_text()
    assert err.count("SIGTERM received") == 1 and "after the command finished" not in err


def test_a_client_of_other_code_runs_the_command_itself(server, root):
    work, sock, log = server
    n = len(_commands(log))
    # a library setting read at import: the server was not imported under it
    r = _cli(root, sock, ["moves", str(root / "samples" / "fan.nc")], work,
             OMP_NUM_THREADS="3")
    assert r.returncode == 0 and r.stdout.count("\n") >= 5
    assert "runs other code" in r.stderr and "running here" in r.stderr
    assert len(_commands(log)) == n


def test_a_second_server_on_the_same_socket_is_refused(server, root):
    work, sock, log = server
    t0 = time.monotonic()
    r = _cli(root, sock, ["serve", "--machine", str(root / "machines" / "mill.yaml")], work)
    assert r.returncode == 2 and "already running" in r.stderr
    assert "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 10         # said before any warm-up


def test_an_idle_server_stops_and_removes_its_socket(root, tmp_path):
    sock, log = tmp_path / "s" / "serve.sock", tmp_path / "log"
    proc = _start_server(root, sock, log, "--idle-timeout", "0.5")
    assert proc.wait(30) == 0
    assert not sock.exists() and "idle: stopping" in log.read_text()
    # and with no server a command runs on its own
    r = _cli(root, sock, ["moves", str(root / "samples" / "fan.nc")], tmp_path)
    assert r.returncode == 0 and r.stderr == ""


def test_a_server_refuses_a_bad_machine_file_and_an_open_folder(root, tmp_path):
    sock = tmp_path / "s" / "serve.sock"
    r = _cli(root, sock, ["serve", "--machine", str(tmp_path / "nope.yaml")], tmp_path)
    assert r.returncode == 2 and "nope.yaml" in r.stderr and "Traceback" not in r.stderr
    assert not sock.exists()
    (tmp_path / "open").mkdir(mode=0o755)
    (tmp_path / "open").chmod(0o755)
    r = _cli(root, tmp_path / "open" / "serve.sock",
             ["serve", "--machine", str(root / "machines" / "mill.yaml")], tmp_path)
    assert r.returncode == 2 and "mode 0700" in r.stderr
    assert not (tmp_path / "open" / "serve.sock").exists()

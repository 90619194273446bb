"""`postproc watch DIR`, for real: a subprocess watching a folder that a slow "CAM" writes into."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MACHINE = ROOT / "machines" / "mill.yaml"
BAD = "G21 G90\nG1 X10 F600\nG2 X20 Y0 R2\nM2\n"        # line 3: unreachable arc


def _watch(folder, *extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    log = open(folder.parent / f"watch-{time.monotonic_ns()}.log", "w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "postproc", "watch", str(folder), "--machine", str(MACHINE),
         "--writers", "csv,linuxcnc", "--no-plot", *extra],
        stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    return proc, log


def _text(log):
    log.flush()
    return Path(log.name).read_text()


def _wait_for(log, proc, needle, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        text = _text(log)
        if needle in text:
            return text
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    raise AssertionError(f"no {needle!r} within {timeout_s} s; log:\n{_text(log)}")


def _write_slowly(path, text, pieces, pause_s):
    """A CAM writing its program in pieces, with pauses shorter than the settle time."""
    step = -(-len(text) // pieces)
    with open(path, "w") as f:
        for i in range(0, len(text), step):
            f.write(text[i:i + step])
            f.flush()
            time.sleep(pause_s)


@pytest.mark.slow
def test_watch_processes_complete_programs_once_and_survives_bad_ones(tmp_path, short_part_text):
    folder = tmp_path / "cam out"
    folder.mkdir()
    # Up to date: processed by hand earlier (its report is newer than it and the machine).
    (folder / "old.nc").write_text(short_part_text)
    (folder / "old.report.json").write_text("{}\n")
    t_new = max((folder / "old.nc").stat().st_mtime, MACHINE.stat().st_mtime) + 5
    os.utime(folder / "old.report.json", (t_new, t_new))

    proc, log = _watch(folder, "--settle", "1.0", "--poll", "0.2")
    try:
        _wait_for(log, proc, "watching", 60)
        (folder / "bad.nc").write_text(BAD)
        _wait_for(log, proc, "bad.nc: error", 30)
        # A program arriving in 8 pieces over ~2.8 s: read once, after its last piece.
        _write_slowly(folder / "part.nc", short_part_text, pieces=8, pause_s=0.4)
        assert "part.nc: running" not in _text(log)        # not while it was being written
        text = _wait_for(log, proc, "part.nc: done", 180)

        # A job interrupted by SIGTERM leaves nothing behind, and the watcher exits 0.
        # (four times the motion: its job must still be running 0.5 s after it starts)
        (folder / "part2.nc").write_text(short_part_text.replace(
            "G1 X10\nG1 Y5\nG1 X0 Y0\n", "G1 X8\nG1 Y5\nG1 X0 Y0\n" * 4))
        _wait_for(log, proc, "part2.nc: running", 30)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
        text = _text(log)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    assert "old.nc: up to date, skipped" in text
    assert "old.nc: running" not in text
    # The bad program's error names file and line; the watch went on to the next one.
    assert f"{folder / 'bad.nc'}:3:" in text and "Traceback" not in text
    assert text.count("part.nc: running") == 1, text
    # All of it was read: the table reaches the program's last motion line.
    table = np.loadtxt(folder / "part.uc.csv", delimiter=",", skiprows=1)
    last_motion = max(i for i, l in enumerate(short_part_text.splitlines(), 1)
                      if l.startswith("G1"))
    assert table[:, 1].max() == last_motion
    # Its own outputs (the LinuxCNC program copy is a .ngc) are never taken for programs.
    assert (folder / "part.linuxcnc.ngc").is_file()
    assert not re.search(r"^\S+ part\.linuxcnc\.ngc:", text, re.M)
    # Stopped cleanly: said so; the interrupted job wrote nothing, left no staging folder.
    assert "stopped (SIGTERM)" in text
    assert not [p.name for p in folder.iterdir() if p.name.startswith("part2.")
                and p.name != "part2.nc"]
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == [".postproc-watch.json"]
    manifest = json.loads((folder / ".postproc-watch.json").read_text())
    assert sorted(manifest["programs"]["part.nc"]["outputs"]) == sorted(
        p.name for p in folder.iterdir() if p.name.startswith("part.") and p.name != "part.nc")

    # A new watcher knows what is up to date (ours and not), and which files are outputs.
    once = subprocess.run(
        [sys.executable, "-m", "postproc", "watch", str(folder), "--machine", str(MACHINE),
         "--writers", "csv,linuxcnc", "--no-plot", "--once"],
        capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT,
        timeout=120)
    assert once.returncode == 0, once.stderr
    assert "part.nc: up to date, skipped" in once.stdout
    assert "old.nc: up to date, skipped" in once.stdout
    assert "part.nc: running" not in once.stdout
    assert "part2.nc: done" in once.stdout                    # the interrupted one, redone
    assert not re.search(r"^\S+ part2?\.linuxcnc\.ngc:", once.stdout, re.M)


def test_watch_refuses_a_missing_folder_and_a_bad_writer(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "postproc", "watch"]
    missing = subprocess.run(cmd + [str(tmp_path / "nope"), "--machine", str(MACHINE)],
                             capture_output=True, text=True, env=env, cwd=ROOT)
    assert missing.returncode == 2 and "nope: not a folder" in missing.stderr
    typo = subprocess.run(cmd + [str(tmp_path), "--machine", str(MACHINE), "--writers", "cvs"],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    assert typo.returncode == 2 and "did you mean 'csv'" in typo.stderr
    assert "Traceback" not in missing.stderr + typo.stderr
    assert list(tmp_path.iterdir()) == []


def test_up_to_date_means_outputs_newer_than_program_and_machine(tmp_path, short_part_text):
    from postproc.cam.watch import MANIFEST_NAME, FolderWatcher, _Sig

    machine = tmp_path / "mill.yaml"
    machine.write_text(MACHINE.read_text())
    program = tmp_path / "p.nc"
    program.write_text(short_part_text)
    sig = _Sig.of(program)
    outs = [tmp_path / "p.uc.csv", tmp_path / "p.linuxcnc.ngc"]
    for o in outs:
        o.write_text("x\n")
    later = max(program.stat().st_mtime, machine.stat().st_mtime) + 10
    for o in outs:
        os.utime(o, (later, later))
    (tmp_path / MANIFEST_NAME).write_text(json.dumps({"version": 1, "programs": {"p.nc": {
        "program": [sig.mtime_ns, sig.size], "writers": "csv,linuxcnc",
        "outputs": [o.name for o in outs]}}}))
    w = FolderWatcher(tmp_path, machine, writers="csv,linuxcnc", log=open(os.devnull, "w"))
    assert w.up_to_date(program, sig)
    assert [p.name for p in w.programs()] == ["p.nc"]          # the .ngc output is not one
    assert not FolderWatcher(tmp_path, machine, writers="csv",
                             log=open(os.devnull, "w")).up_to_date(program, sig)
    os.utime(machine, (later + 10, later + 10))               # the machine file changed
    assert not w.up_to_date(program, sig)
    os.utime(machine, (later - 20, later - 20))
    assert w.up_to_date(program, sig)
    outs[1].unlink()                                          # an output is missing
    assert not w.up_to_date(program, sig)

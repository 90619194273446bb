#!/usr/bin/python3
"""Headless LinuxCNC driver: the ``[DISPLAY]DISPLAY`` program of postproc's controller run.

Runs under the SYSTEM python3 (LinuxCNC's ``linuxcnc`` module is not in postproc's venv);
it imports nothing of postproc. LinuxCNC's start script runs it as ``PROG -ini FILE.ini``
once HAL and task are up, and shuts LinuxCNC down when it exits.

It reads ``postproc_run.json`` next to the INI (program, sampler output, timeout), starts
``halsampler`` (the sampler component is loaded by the INI's HAL files), then: E-stop
reset, machine on, home all joints (HOME_SEARCH_VEL = 0 homes in place), MODE_AUTO,
program_open, AUTO_RUN, and waits for an idle interpreter, an empty queue and
in-position (with ``abort_after_s``: runs, aborts, and runs again). Every 0.1 s it writes ``elapsed_s line`` to the progress file. Exit 0 when the
program ran to its end, 3 on a LinuxCNC error message, 4 on timeout.
"""

import json
import os
import signal
import subprocess
import sys
import time

import linuxcnc


def main():
    ini = sys.argv[sys.argv.index("-ini") + 1]
    folder = os.path.dirname(os.path.abspath(ini))
    with open(os.path.join(folder, "postproc_run.json")) as f:
        job = json.load(f)
    status = open(job["status_path"], "w")

    def say(msg):
        status.write(msg + "\n")
        status.flush()

    s = linuxcnc.stat()
    c = linuxcnc.command()
    e = linuxcnc.error_channel()
    t_end = time.monotonic() + 30.0
    while True:
        try:
            s.poll()
            break
        except linuxcnc.error:
            if time.monotonic() > t_end:
                say("error: no status from LinuxCNC")
                return 3
            time.sleep(0.05)

    def wait(cond, timeout, what):
        t_end = time.monotonic() + timeout
        while True:
            s.poll()
            err = e.poll()
            if err:
                say(f"error: {err[1]}")
                raise SystemExit(3)
            if cond():
                return
            if time.monotonic() > t_end:
                say(f"timeout: {what}")
                raise SystemExit(4)
            time.sleep(0.01)

    c.state(linuxcnc.STATE_ESTOP_RESET)
    c.wait_complete()
    c.state(linuxcnc.STATE_ON)
    c.wait_complete()
    wait(lambda: s.task_state == linuxcnc.STATE_ON, 10, "machine on")
    c.home(-1)
    wait(lambda: all(s.homed[:s.joints]), 10, "homing")
    c.mode(linuxcnc.MODE_AUTO)
    c.wait_complete()
    wait(lambda: s.task_mode == linuxcnc.MODE_AUTO, 10, "auto mode")
    if job.get("time_scale", 1) != 1:
        c.feedrate(float(job["time_scale"]))     # see sim.ini_text: the run k times faster
        c.wait_complete()
    c.program_open(job["program"])
    c.wait_complete()
    sampler = subprocess.Popen(["halsampler", "-c", str(job.get("record_channel", 0))],
                               stdout=open(job["samples_path"], "w"), stderr=subprocess.DEVNULL)
    # the writer's logger (channel 0), captured as its HAL file tells a user to
    logger = (subprocess.Popen(["halsampler", "-c", "0", "-t"], stdout=open(job["log_path"], "w"),
                               stderr=subprocess.DEVNULL) if job.get("log_path") else None)
    try:
        time.sleep(0.2)
        # "abort_after_s": abort the first run that long after AUTO_RUN, then run again
        # (the stale-rows test); the recording holds both runs.
        abort_after = job.get("abort_after_s")
        if abort_after is not None:
            c.auto(linuxcnc.AUTO_RUN, 0)
            time.sleep(abort_after)
            c.abort()
            wait(lambda: s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0
                 and s.inpos, 10, "abort")
            time.sleep(0.5)
            c.mode(linuxcnc.MODE_AUTO)
            c.wait_complete()
            say("aborted")
        c.auto(linuxcnc.AUTO_RUN, 0)
        t0 = time.monotonic()
        wait(lambda: s.interp_state != linuxcnc.INTERP_IDLE, 5, "program start")
        progress = open(job["progress_path"], "w")

        def done():
            progress.seek(0)
            progress.write(f"{time.monotonic() - t0:.3f} {s.motion_line}\n")
            progress.flush()
            return (s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0 and s.inpos
                    and s.exec_state == linuxcnc.EXEC_DONE)
        wait(done, job["timeout_s"], f"program end (motion line {s.motion_line})")
        time.sleep(0.2)         # let halsampler drain the sampler FIFO
        say(f"done {time.monotonic() - t0:.3f}")
        with open(os.path.join(folder, "hal_show.txt"), "w") as f:
            subprocess.run(["halcmd", "show", "pin", "streamer", "postproc"], stdout=f)
            subprocess.run(["halcmd", "show", "thread"], stdout=f)
    finally:
        for p in (sampler, logger):
            if p is None:
                continue
            p.send_signal(signal.SIGINT)
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())

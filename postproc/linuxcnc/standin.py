"""The virtual CNC standing in for the drive that LinuxCNC's simulator does not have.

A headless LinuxCNC run with the writer's logger logs, from LinuxCNC's own HAL, every servo
period: the joints' position commands (``motor-pos-cmd``), the simulator's feedback (its
loop-back: the command itself), the pid output (its gains are zero: the bias) and the u_c the
streamer actually put on ``pid.N.bias``. A loop-back joint has no friction to learn from, so
for the measured position and the control signal the virtual CNC takes the drive's place:
the logged commanded trajectory and the logged u_c are played on the plant (the machine
file's P-PI controller, the plant file's mechanics, friction and sensors), and the plant's
measured position and DAC output replace the log's ``meas`` and ``u`` columns. Everything
that times the run (the trajectory, the stream and its gate) stays LinuxCNC's.
"""

from __future__ import annotations

import numpy as np

from postproc.canon import Reference
from postproc.config import Machine, Plant
from postproc.identify.log import IdentLog
from postproc.plant.simulator import PlantResponse
from postproc.refine.virtual import plant_log


def drive_stand_in(log: IdentLog, machine: Machine, plant: Plant) -> tuple[IdentLog,
                                                                           PlantResponse]:
    """The run log as a drive on ``plant`` would have logged it, and the plant's response.

    Parameters
    ----------
    log : IdentLog
        A LinuxCNC run log with u_c (the writer's logger), N rows, every axis present.
    machine : Machine
    plant : Plant

    Returns
    -------
    IdentLog
        ``cmd_mm`` and ``uc_V`` as logged; ``meas_mm`` the plant's measured position (N, 3)
        mm and ``u_V`` its DAC output u_a (N, 3) V.
    PlantResponse
        The plant's run; its ``error_um`` is the true tracking error R − P, µm.
    """
    if log.uc_V is None or not log.present.all():
        raise ValueError("drive_stand_in needs a run log of all three axes with u_c")
    n = len(log)
    ref = Reference(t_s=log.t_s - log.t_s[0], position_mm=log.cmd_mm,
                    line=np.zeros(n, dtype=np.int64), sample_period_s=log.sample_period_s,
                    source=log.source)
    return plant_log(ref, machine, plant, log.uc_V, log.t_s,
                     f"{log.source} (drive: the virtual CNC)")

"""Drive the three FMUs through fmpy with varied FMI access patterns; save every value read (a child process).

    python wrapper_driver.py FMU_DIR OUT.npy

A Gauss-Seidel loop of the paper scenario (fault at 0.3 s, disturbance from 0.1 s,
600 steps) in which, besides the loop's own reads and writes, some steps read the
outputs before setting the inputs, read mixed batches (an output with a parameter,
an input read back), and one step saves the FMU states, takes ten perturbed steps
and restores them.  Ends with ``os._exit(0)``: pythonfmu's stock binary can crash
at interpreter exit, after the results are written (issue 16).
"""
from __future__ import annotations

import os
import sys

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

H, N = 1e-3, 600
PARAMS = {"VtolPlant": {"fault_onset[2]": 0.3, "dist_onset": 0.1}}


class Fmu:
    def __init__(self, fmu_dir: str, name: str):
        d = extract(os.path.join(fmu_dir, f"{name}.fmu"))
        md = read_model_description(d)
        self.s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                           instanceName=name)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        self.s.instantiate(loggingOn=False)
        self.s.setupExperiment(startTime=0.0)
        for k, v in PARAMS.get(name, {}).items():
            self.s.setReal([self.vr[k]], [v])

    def get(self, names):
        return self.s.getReal([self.vr[n] for n in names])

    def set(self, names, values):
        self.s.setReal([self.vr[n] for n in names], list(values))


def vec(name, n):
    return [f"{name}[{i + 1}]" for i in range(n)]


def main(fmu_dir: str, out: str) -> None:
    plant, bank, ctrl = (Fmu(fmu_dir, n) for n in ("VtolPlant", "UioBank", "PimController"))
    for f in (plant, bank, ctrl):
        f.s.enterInitializationMode()
    for f in (plant, bank, ctrl):
        f.s.exitInitializationMode()
    rows, u = [], [0.0, 0.0]
    ctrl_in = vec("x_hat", 4) + vec("gamma_hat", 2) + vec("alarm", 2) + vec("gamma_std", 2) + vec("gamma_true", 2)
    for k in range(N + 1):
        t = k * H
        row = []
        if k % 5 == 0:  # outputs read before this step's inputs are set (stale after the step)
            row += bank.get(bank.outs) + ctrl.get(ctrl.outs)
        p = plant.get(plant.outs)
        y, gamma = p[:4], p[8:10]
        bank.set(vec("y", 4) + vec("u", 2), y + u)
        xh = bank.get(vec("x_hat", 4))
        b = bank.get(bank.outs)
        g = dict(zip(bank.outs, b))
        ctrl.set(ctrl_in, xh + [g[n] for n in vec("gamma_hat", 2) + vec("alarm", 2) + vec("gamma_std", 2)] + gamma)
        u = ctrl.get(vec("u", 2))
        plant.set(vec("u", 2), u)
        row += p + xh + b + u + ctrl.get(ctrl.outs)
        if k % 7 == 0:  # mixed batches: outputs with a parameter, an input read back
            row += bank.get(["x_hat[1]", "threshold[1]", "r_norm[2]"]) + ctrl.get(["u[1]", "Kn[1,1]", "x_hat[2]"])
        if k == 250:  # save, ten perturbed steps, restore
            states = [f.s.getFMUstate() for f in (plant, bank, ctrl)]
            for j in range(10):
                plant.set(vec("u", 2), [1.0, -1.0])
                bank.set(vec("y", 4), [0.1 * j] * 4)
                for f in (plant, bank, ctrl):
                    f.s.doStep(t + j * H, H)
                row += bank.get(bank.outs[:4])
            for f, st in zip((plant, bank, ctrl), states):
                f.s.setFMUstate(st)
                f.s.freeFMUstate(st)
            row += bank.get(bank.outs) + ctrl.get(ctrl.outs)
        rows.append(np.array(row))
        if k < N:
            for f in (plant, bank, ctrl):
                f.s.doStep(t, H)
    np.save(out, np.concatenate(rows))
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

"""Run an ``.ssp`` with libcosimpy (OSP libcosim): the independent second tool of the cross-checks.

A test and benchmark helper, not part of the package: ``tests/orchestration``
and ``benchmarks/bench_master.py`` import it.  libcosim's fixed-step algorithm
steps every FMU from ``t_k`` with the inputs set from the outputs at ``t_k`` and
transfers outputs after the step, i.e. the same semantics as our ``"jacobi"``.
Its initialization also propagates connected values before the first step.
Time is integer nanoseconds in libcosim, so ``step`` should be a whole number
of nanoseconds.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np

from ftcfmu.orchestration.results import to_structured
from ftcfmu.orchestration.system import SystemFileError, split_ref

__all__ = ["run_ssp_libcosim"]


def run_ssp_libcosim(ssp: str | Path, stop: float, step: float,
                     variables: Sequence[str]) -> np.ndarray:
    """Run an ``.ssp`` with libcosimpy (fixed step) and sample ``variables``.

    Parameters
    ----------
    ssp : path
        ``.ssp`` archive (extracted to a temporary directory) or an extracted directory.
    stop, step : float
        Stop time and step size in seconds (``step`` should be whole nanoseconds).
    variables : sequence of str
        ``"component.variable"`` Real variables to sample.

    Returns
    -------
    numpy.ndarray
        Structured array (``time`` + variables), rows at ``t_k = k*step`` for
        ``k = 1..N``: libcosim initializes the FMUs during its first step, so
        there is no row at ``t_0``.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    ssp = Path(ssp)
    tmp = None
    if ssp.is_file():
        tmp = tempfile.mkdtemp(prefix="ftcfmu_cosim_")
        with zipfile.ZipFile(ssp) as z:
            z.extractall(tmp)
        d = Path(tmp)
    else:
        d = ssp
    try:
        log_output_level(CosimLogLevel.ERROR)
        step_ns = int(round(step * 1e9))
        n = int(round(stop / step))
        ex = CosimExecution.from_ssp_file(str(d), step_ns)
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        idx = {}
        for info in ex.slave_infos():
            vars_ = {v.name.decode(): v.reference for v in ex.slave_variables(info.index)}
            idx[info.name.decode()] = (info.index, vars_)
        refs = []
        for r in variables:
            c, v = split_ref(r, ssp)
            if c not in idx or v not in idx[c][1]:
                raise SystemFileError("unknown variable in libcosim execution", ssp, c, v)
            refs.append((idx[c][0], idx[c][1][v]))
        rows = np.zeros((n, 1 + len(refs)))
        # one observer call per slave and step: (slave, its value references, their columns)
        groups = {}
        for j, (si, vr) in enumerate(refs):
            groups.setdefault(si, ([], []))
            groups[si][0].append(vr)
            groups[si][1].append(1 + j)
        groups = [(si, vrs, np.array(cols)) for si, (vrs, cols) in groups.items()]
        for k in range(n):
            if not ex.step(1):
                raise RuntimeError(f"libcosim step {k} failed")
            rows[k, 0] = (k + 1) * step
            for si, vrs, cols in groups:
                rows[k, cols] = obs.last_real_values(si, vrs)
        del ex
        return to_structured(rows, list(variables))
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)

"""SSP 1.0 export of a loaded system: check it, then write the archive.

The format itself (SSD layout, annotations, the value text) lives in
:mod:`ftcfmu.orchestration.formats`; loading an ``.ssp`` is
:meth:`System.load <ftcfmu.orchestration.system.System.load>`.  This module
adds what only a checked system knows: each FMU's connectors (its inputs and
outputs with their types) and the parameter values resolved against the
model description (``"A"`` expanded to ``A[1,1]`` ..., each with its type).
"""

from __future__ import annotations

from pathlib import Path

from . import formats
from .checks import check_system
from .system import System

__all__ = ["export_ssp"]


def export_ssp(system: System, out_path: str | Path) -> Path:
    """Write ``system`` as an SSP 1.0 archive.

    Parameters
    ----------
    system : System
        A loaded system (checked first: errors raise :class:`SystemFileError`).
    out_path : path
        The ``.ssp`` file to write (missing folders are created).

    Returns
    -------
    Path
        ``out_path``.
    """
    if not isinstance(system, System):
        raise TypeError(f"export_ssp takes a System (load a file with System.load), got {type(system).__name__}")
    chk = check_system(system)
    comps = []
    for comp, cc in zip(system.components, chk.components):
        connectors = [(v.name, v.causality, v.type) for v in cc.md.modelVariables
                      if v.causality in ("input", "output") and v.type in formats.SSP_TYPES]
        params = [(v.name, "Integer" if v.type == "Enumeration" else v.type, value) for v, value in cc.starts]
        comps.append({"name": comp.name, "fmu": comp.fmu, "connectors": connectors, "parameters": params,
                      "step": comp.step})
    exp = system.experiment
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    return formats.write_ssp(
        Path(out_path), name=system.name, components=comps,
        connections=[(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections],
        experiment={"start": exp.start, "stop": exp.stop, "step": exp.step, "algorithm": exp.algorithm,
                    "order": exp.order},
        record=system.record, faults=[f.as_dict() for f in system.faults])

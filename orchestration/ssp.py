"""SSP 1.0 export of a loaded system: check it, then write the archive.

The format itself (SSD layout, annotations, the value text) lives in
:mod:`ftcfmu.orchestration.formats`; loading an ``.ssp`` is
:meth:`System.load <ftcfmu.orchestration.system.System.load>`.  This module
adds what only a checked system knows: each FMU's connectors (its inputs and
outputs with their types) and the parameter values resolved against the
model description (``"A"`` expanded to ``A[1,1]`` ..., each with its type), and the
Enumeration types of its connectors and parameters (an Enumeration value is written as
its item name; a type name used by two FMUs with different items is written as
``component.type``).
"""

from __future__ import annotations

from pathlib import Path

from . import formats
from .checks import TYPES, check_system, enum_items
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
    enums: dict[str, list[tuple[str, int]]] = {}

    def enum_name(comp: str, v) -> str:
        items = list(enum_items(v).items())
        name = getattr(v.declaredType, "name", None) or v.name
        if enums.setdefault(name, items) != items:
            name = f"{comp}.{name}"
            enums[name] = items
        return name

    def param(comp: str, v, value) -> tuple:
        if v.type != "Enumeration":
            return v.name, v.type, value
        enum_name(comp, v)
        return v.name, "Enumeration", next(n for n, x in enum_items(v).items() if x == value)

    for comp, cc in zip(system.components, chk.components):
        connectors = [(v.name, v.causality, v.type) + ((enum_name(comp.name, v),) if v.type == "Enumeration" else ())
                      for v in cc.md.modelVariables
                      if v.causality in ("input", "output") and v.type in TYPES]
        params = [param(comp.name, v, value) for v, value in cc.starts]
        comps.append({"name": comp.name, "fmu": comp.fmu, "connectors": connectors, "parameters": params,
                      "step": comp.step})
    exp = system.experiment
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    return formats.write_ssp(
        Path(out_path), name=system.name, components=comps,
        connections=[(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections],
        experiment={"start": exp.start, "stop": exp.stop, "step": exp.step, "algorithm": exp.algorithm,
                    "order": exp.order},
        record=system.record, faults=[f.as_dict() for f in system.faults], enumerations=enums)

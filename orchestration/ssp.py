"""SSP 1.0 export and import, and a libcosimpy runner for cross-checks.

Export (:func:`export_ssp`) writes ``SystemStructure.ssd`` (validated by
fmpy's SSP 1.0 schema) and the FMUs under ``resources/``.  Parameter and start
values are bound inline (``ssd:ParameterBindings/ssd:ParameterValues/
ssv:ParameterSet``, one set per component, named after it).  The experiment
goes to ``ssd:DefaultExperiment`` (start/stop), with two annotations: the
Open Simulation Platform one (``osp:FixedStepAlgorithm baseStepSize``, read by
libcosim) and ``org.ftcfmu`` (step, algorithm, recorded variables).  Every
connector has a type element (libcosim requires it) and the XML prefixes are
exactly ``ssd:``, ``ssc:``, ``ssv:`` (libcosim matches tag names literally).

Import (:func:`load_ssp`) reads the SSD with :func:`fmpy.ssp.ssd.read_ssd`,
then the parameter bindings (inline and ``.ssv`` files: fmpy's
``simulate_ssp`` ignores them) and the experiment; the FMUs are extracted to a
temporary directory kept for the life of the process.

libcosim (:func:`run_ssp_libcosim`): its fixed-step algorithm steps every FMU
from ``t_k`` with the inputs set from the outputs at ``t_k`` and transfers
outputs after the step, i.e. the same semantics as our ``"jacobi"``.  Its
initialization also propagates connected values before the first step.
Time is integer nanoseconds in libcosim, so ``step`` should be a whole number
of nanoseconds.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np

from .checks import check_system
from .system import Component, Connection, Experiment, System, SystemFileError, as_system

__all__ = ["export_ssp", "load_ssp", "run_ssp_libcosim", "extract_ssp"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "ftcfmu": "https://github.com/ftcfmu/ftcfmu/SSP/Annotations",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)

_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


def _q(tag: str) -> str:
    p, _, local = tag.partition(":")
    return f"{{{NS[p]}}}{local}"


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def export_ssp(system: System | str | Path, out_path: str | Path) -> Path:
    """Write ``system`` as an SSP 1.0 archive.

    Parameters
    ----------
    system : System or path
        System (checked first: errors raise :class:`SystemFileError`).
    out_path : path
        The ``.ssp`` file to write.

    Returns
    -------
    Path
        ``out_path``.
    """
    system = as_system(system)
    chk = check_system(system)
    out_path = Path(out_path)
    exp = system.experiment
    root = ET.Element(_q("ssd:SystemStructureDescription"), {"version": "1.0", "name": system.name})
    sysel = ET.SubElement(root, _q("ssd:System"), {"name": system.name})
    elements = ET.SubElement(sysel, _q("ssd:Elements"))
    resources: dict[Path, str] = {}
    used: set[str] = set()
    for comp, cc in zip(system.components, chk.components):
        key = Path(comp.fmu).resolve()
        if key not in resources:
            name = key.name if key.name not in used else f"{comp.name}_{key.name}"
            used.add(name)
            resources[key] = f"resources/{name}"
        el = ET.SubElement(elements, _q("ssd:Component"), {
            "name": comp.name, "source": resources[key], "type": "application/x-fmu-sharedlibrary"})
        conns = ET.SubElement(el, _q("ssd:Connectors"))
        for v in cc.md.modelVariables:
            if v.causality in ("input", "output") and v.type in _TYPES[:4]:
                c = ET.SubElement(conns, _q("ssd:Connector"), {"name": v.name, "kind": v.causality})
                ET.SubElement(c, _q(f"ssc:{v.type}"))
        if cc.starts:
            pbs = ET.SubElement(el, _q("ssd:ParameterBindings"))
            pb = ET.SubElement(pbs, _q("ssd:ParameterBinding"))
            pvs = ET.SubElement(pb, _q("ssd:ParameterValues"))
            ps = ET.SubElement(pvs, _q("ssv:ParameterSet"), {"version": "1.0", "name": comp.name})
            params = ET.SubElement(ps, _q("ssv:Parameters"))
            for v, value in cc.starts:
                p = ET.SubElement(params, _q("ssv:Parameter"), {"name": v.name})
                t = "Integer" if v.type == "Enumeration" else v.type
                ET.SubElement(p, _q(f"ssv:{t}"), {"value": _fmt(value)})
    if system.connections:
        conns = ET.SubElement(sysel, _q("ssd:Connections"))
        for c in system.connections:
            ET.SubElement(conns, _q("ssd:Connection"), {
                "startElement": c.src, "startConnector": c.src_var,
                "endElement": c.dst, "endConnector": c.dst_var})
    de = ET.SubElement(root, _q("ssd:DefaultExperiment"),
                       {"startTime": repr(exp.start), "stopTime": repr(exp.stop)})
    anns = ET.SubElement(de, _q("ssd:Annotations"))
    osp = ET.SubElement(anns, _q("ssc:Annotation"), {"type": "com.opensimulationplatform"})
    alg = ET.SubElement(osp, _q("osp:Algorithm"))
    ET.SubElement(alg, _q("osp:FixedStepAlgorithm"), {"baseStepSize": repr(exp.step)})
    ours = ET.SubElement(anns, _q("ssc:Annotation"), {"type": "org.ftcfmu"})
    attrs = {"step": repr(exp.step), "algorithm": exp.algorithm}
    if exp.order is not None:
        attrs["order"] = " ".join(exp.order)
    fe = ET.SubElement(ours, _q("ftcfmu:Experiment"), attrs)
    if system.record is not None:
        for r in system.record:
            ET.SubElement(fe, _q("ftcfmu:Record"), {"variable": r})
    ET.indent(root)
    xml = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out_path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        for src, arc in resources.items():
            z.write(src, arc)
    return out_path


_extracted: list[str] = []


@atexit.register
def _cleanup() -> None:  # pragma: no cover
    for d in _extracted:
        shutil.rmtree(d, ignore_errors=True)


def extract_ssp(ssp: str | Path, dest: str | Path | None = None) -> Path:
    """Unzip an ``.ssp`` (to a temporary directory removed at exit if ``dest`` is None)."""
    if dest is None:
        dest = tempfile.mkdtemp(prefix="ftcfmu_ssp_")
        _extracted.append(dest)
    dest = Path(dest)
    with zipfile.ZipFile(ssp) as z:
        z.extractall(dest)
    return dest


def _value(param, where: str, comp: str):
    t, v = param.type, param.value
    try:
        if t == "Real":
            return float(v)
        if t in ("Integer", "Enumeration"):
            return int(v)
        if t == "Boolean":
            return v.strip().lower() in ("true", "1")
        if t == "String":
            return v
    except (TypeError, ValueError):
        pass
    raise SystemFileError(f"cannot read parameter value {v!r} of type {t}", where, comp, param.name)


def load_ssp(path: str | Path, step: float | None = None, stop: float | None = None,
             algorithm: str | None = None) -> System:
    """Load an ``.ssp`` archive as a :class:`System`.

    Parameters
    ----------
    path : path
        The archive.
    step, stop, algorithm : optional
        Override or supply the experiment (an SSP made elsewhere may lack a step size).

    Raises
    ------
    SystemFileError
        Unsupported content (nested systems, parameter mappings, linear
        transformations, system-level bindings) or missing step size.
    """
    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    where = str(path)
    try:
        ssd = read_ssd(str(path))
    except Exception as e:  # fmpy raises bare Exception on schema errors
        raise SystemFileError(f"cannot read SSP: {e}", path) from None
    top = ssd.system
    if top.parameterBindings:
        raise SystemFileError("system-level parameter bindings are not supported", path)
    root_dir = extract_ssp(path)
    comps = []
    for el in top.elements:
        if el.__class__.__name__ != "Component":
            raise SystemFileError(f"unsupported element {el.__class__.__name__} (only FMU components)",
                                  path, el.name)
        params: dict = {}
        for b in el.parameterBindings:
            if any(getattr(m, "mappingEntries", None) for m in b.parameterMapping):
                raise SystemFileError("parameter mappings are not supported", path, el.name)
            prefix = b.prefix or ""
            for ps in b.parameterValues:
                for p in ps.parameters:
                    name = p.name[len(prefix):] if prefix and p.name.startswith(prefix) else p.name
                    params[name] = _value(p, where, el.name)
        comps.append(Component(name=el.name, fmu=root_dir / el.source, parameters=params))
    conns = []
    for c in top.connections:
        if getattr(c, "linearTransformation", None) is not None:
            raise SystemFileError(f"connection {c.startElement}.{c.startConnector}: linear "
                                  f"transformations are not supported", path)
        conns.append(Connection(c.startElement, c.startConnector, c.endElement, c.endConnector))

    # experiment: fmpy does not read DefaultExperiment; parse it ourselves
    tree = ET.parse(root_dir / "SystemStructure.ssd").getroot()
    de = tree.find("ssd:DefaultExperiment", NS)
    start, t_stop, t_step, alg, order, record = 0.0, None, None, "gauss-seidel", None, None
    if de is not None:
        start = float(de.get("startTime", 0.0))
        t_stop = float(de.get("stopTime")) if de.get("stopTime") else None
        fs = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if fs is not None:
            t_step = float(fs.get("baseStepSize"))
        fe = de.find("ssd:Annotations/ssc:Annotation/ftcfmu:Experiment", NS)
        if fe is not None:
            t_step = float(fe.get("step", t_step))
            alg = fe.get("algorithm", alg)
            order = tuple(fe.get("order").split()) if fe.get("order") else None
            recs = fe.findall("ftcfmu:Record", NS)
            record = tuple(r.get("variable") for r in recs) if recs else None
    t_step = step if step is not None else t_step
    t_stop = stop if stop is not None else t_stop
    if t_step is None or t_stop is None:
        raise SystemFileError("the SSP gives no step size or stop time: pass step= / stop= "
                              "(CLI: --step / --stop)", path)
    exp = Experiment(start=start, stop=t_stop, step=t_step, algorithm=algorithm or alg, order=order)
    return System(components=tuple(comps), connections=tuple(conns), experiment=exp,
                  record=record, source=path.resolve(), name=ssd.name or top.name or path.stem)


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

    from .results import to_structured
    from .system import split_ref

    ssp = Path(ssp)
    tmp = None
    if ssp.is_file():
        tmp = tempfile.mkdtemp(prefix="ftcfmu_cosim_")
        d = extract_ssp(ssp, tmp)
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

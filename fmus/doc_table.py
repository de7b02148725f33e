"""Print a Markdown table of each ftcfmu FMU's variables, read from the built modelDescription.

Usage::

    python -m ftcfmu.fmus.doc_table [--compact] [FMU_OR_DIR ...]

Without arguments the three FMUs are built into a temporary directory first
(:func:`ftcfmu.fmus.build.build_all`).  ``--compact`` folds the elements of a vector
or matrix (``A[1,1]`` .. ``A[4,4]``) into one row when they share causality,
variability and unit; the start column then lists the values row-major.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

from fmpy import read_model_description

__all__ = ["markdown_table", "main"]

_INDEXED = re.compile(r"^(?P<base>[^\[]+)\[(?P<idx>[0-9,]+)\]$")


def _fmt_start(v) -> str:
    if v.start is None:
        return ""
    if v.type == "Real":
        return f"{float(v.start):.10g}"
    return str(v.start)


def _esc(text: str) -> str:
    return (text or "").replace("|", "\\|")


def _strip_index(desc: str) -> str:
    """Drop a trailing ``[i]`` / ``[i,j]`` that fmi_support appends to element descriptions."""
    return re.sub(r"\s*\[[0-9,]+\]$", "", desc or "")


def markdown_table(fmu: str | Path, compact: bool = False) -> str:
    """Markdown section (heading, description, table) for one FMU."""
    md = read_model_description(str(fmu))
    lines = [f"### {md.modelName}", "", _esc(md.description or ""), "",
             "| name | causality | variability | unit | start | description |",
             "|---|---|---|---|---|---|"]
    rows: list[list[str]] = []
    groups: dict[tuple, int] = {}
    for v in md.modelVariables:
        m = _INDEXED.match(v.name)
        key = None
        if compact and m:
            key = (m["base"], v.causality, v.variability, v.unit or "", _strip_index(v.description))
        if key is not None and key in groups:
            row = rows[groups[key]]
            first, last = row[6].split(","), m["idx"].split(",")
            row[0] = f"{m['base']}[" + ",".join(f"{a}..{b}" if a != b else a for a, b in zip(first, last)) + "]"
            row[4] += ", " + _fmt_start(v)
            continue
        row = [v.name, v.causality, v.variability, v.unit or "", _fmt_start(v),
               _strip_index(v.description) if key is not None else (v.description or ""),
               m["idx"] if m else ""]
        if key is not None:
            groups[key] = len(rows)
        rows.append(row)
    for r in rows:
        if compact and r[0].count("..") and r[4]:
            r[4] = f"[{r[4]}]"
        lines.append("| " + " | ".join(_esc(c) for c in r[:6]) + " |")
    return "\n".join(lines) + "\n"


def _fmus(args: list[str]) -> list[Path]:
    out = []
    for a in args:
        p = Path(a)
        out.extend(sorted(p.glob("*.fmu")) if p.is_dir() else [p])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmus", nargs="*", help="FMU files or directories holding them (default: build the three)")
    ap.add_argument("--compact", action="store_true", help="fold vector/matrix elements into one row")
    ns = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ftcfmu_doc_") as tmp:
        if ns.fmus:
            paths = _fmus(ns.fmus)
        else:
            from ftcfmu.fmus.build import build_all
            import contextlib
            with contextlib.redirect_stdout(sys.stderr):
                paths = build_all(Path(tmp))
        print("\n".join(markdown_table(p, ns.compact) for p in paths))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

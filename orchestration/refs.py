"""Variable references and connections: ``"comp.var"`` and ``"a.y -> b.u"`` (parsed in one place).

Below :mod:`~ftcfmu.orchestration.system` and :mod:`~ftcfmu.orchestration.faults`
(both use them; this module imports only :mod:`~ftcfmu.orchestration.errors`).
Variable names may contain dots and brackets: the component name is the text
before the first dot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import SystemFileError

__all__ = ["Connection", "split_ref"]


@dataclass(frozen=True)
class Connection:
    """A connection from an output to an input."""

    src: str
    src_var: str
    dst: str
    dst_var: str

    @classmethod
    def parse(cls, text: str, file: str | Path | None = None) -> "Connection":
        """Parse ``"a.y[1] -> b.u[1]"``."""
        if not isinstance(text, str):
            raise SystemFileError(f"connection {text!r} is not a string 'a.out -> b.in'", file)
        parts = text.split("->")
        if len(parts) != 2:
            raise SystemFileError(f"connection {text!r} is not of the form 'a.out -> b.in'", file)
        (s, sv), (d, dv) = (_split_ref(p.strip(), file, text) for p in parts)
        return cls(s, sv, d, dv)

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


def _split_ref(ref: str, file: str | Path | None, context: str | None = None) -> tuple[str, str]:
    comp, dot, var = ref.partition(".")
    if not dot or not comp or not var:
        where = f" in {context!r}" if context else ""
        raise SystemFileError(f"{ref!r}{where} is not of the form 'component.variable'", file)
    return comp, var


def split_ref(ref: str, file: str | Path | None = None) -> tuple[str, str]:
    """Split ``"comp.var[1]"`` into ``("comp", "var[1]")``."""
    return _split_ref(ref, file)

"""Named parts of a flat state vector.

The stepping components keep all their state in one float vector, so that a
step is a pure function ``state -> state`` and an FMU state is a copy of that
vector.  A :class:`Layout` names its parts once: ``st[layout.alarm]`` instead of
magic indices.
"""
from __future__ import annotations

from typing import Sequence

__all__ = ["Layout"]


class Layout:
    """Consecutive named parts of a flat vector.

    Parameters
    ----------
    parts : ``(name, size)`` pairs in storage order; ``size=None`` declares a
        scalar, whose attribute is an integer index (``st[layout.k]`` is a
        float), any other size a ``slice`` (``st[layout.w]`` is a view).

    Examples
    --------
    >>> lay = Layout([("w", 2), ("k", None)])
    >>> lay.w, lay.k, lay.size
    (slice(0, 2, None), 2, 3)
    >>> lay.signature
    'w:2 k:-'
    """

    def __init__(self, parts: Sequence[tuple[str, int | None]]):
        i = 0
        names = []
        for name, size in parts:
            if hasattr(self, name):
                raise ValueError(f"layout part {name!r} declared twice")
            if size is None:
                setattr(self, name, i)
                i += 1
            else:
                setattr(self, name, slice(i, i + size))
                i += size
            names.append(name)
        self.names = tuple(names)
        self.size = i

    @property
    def signature(self) -> str:
        """The parts' names and sizes in storage order (``"w:2 k:-"``; ``-`` a scalar): equal for equal layouts."""
        return " ".join(f"{name}:{'-' if isinstance(at, int) else at.stop - at.start}"
                        for name, at in ((n, getattr(self, n)) for n in self.names))

    def span(self, first: str, last: str) -> slice:
        """The slice from part ``first`` to part ``last`` inclusive (consecutive parts)."""
        a, b = getattr(self, first), getattr(self, last)
        start = a if isinstance(a, int) else a.start
        stop = b + 1 if isinstance(b, int) else b.stop
        return slice(start, stop)

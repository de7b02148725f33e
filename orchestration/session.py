"""FMU instances kept across runs: unpack, load and instantiate each FMU once, ``fmi2Reset`` between runs.

A :class:`Session` owns unpacked FMU folders and instantiated FMUs.  Given to
:meth:`ftcfmu.orchestration.master.Master.run` (``session=``), a run takes its
instances from it (:meth:`Session.acquire`) and hands them back at the end
(:meth:`Session.release`), after success or failure: each is reset with
``fmi2Reset`` (FMI 2.0 allows it after termination and after an error), so the
next run only sets up the experiment, sets its parameters and initialises.  An
instance that returned ``fmi2Fatal`` or whose reset fails is dropped (freed when
FMI allows it) and the next run instantiates a new one.  Without a session a run
uses a private one, closed at its end (the one-shot behaviour).

Why ``fmi2Reset`` and not ``fmi2SetFMUstate`` to a state saved at start: a saved
state holds the parameters of the run that saved it, and FMI 2.0 sets fixed
parameters only before initialisation, which a restored state is past; reset is
the FMI way back to "instantiated" (``benchmarks/bench_campaign.py`` prints both
costs).  Our slaves rebuild their Python object on reset (a fresh slave, nothing
carried over); ``tests/campaign/test_campaign_reuse.py`` checks that a reused
instance gives the rows of a fresh one, bit for bit, also after a failed run.

Use it as a context manager (``with Session() as s: master.run(session=s)``);
:meth:`Session.close` frees every instance and removes the folders.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

from .fmi import FmiCallError, Instance, open_instance, remove_unpacked, unpack

__all__ = ["Session"]

log = logging.getLogger(__name__)


class Session:
    """Unpacked FMUs and idle, reset instances, reused by every run given this session.

    Attributes
    ----------
    instantiations : int
        Instances created so far (a reused one is not counted again).
    reuses : int
        Runs' instances that came from the idle pool.
    """

    def __init__(self) -> None:
        self._folders: dict[Path, Path] = {}
        #: (component name, FMU file, GUID) -> idle instance (reset, ready for setupExperiment)
        self._idle: dict[tuple[str, Path, str], Instance] = {}
        self._busy: dict[int, tuple[tuple[str, Path, str], Instance]] = {}  # handed out, not yet back
        self.instantiations = 0
        self.reuses = 0
        self.closed = False

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def acquire(self, name: str, fmu: Path, md: Any) -> Instance:
        """An instance of ``fmu`` for component ``name``: an idle one (already instantiated), else a new one.

        A new one is loaded but not instantiated (``Instance.instantiated`` is False):
        the master instantiates it with its logging setting.
        """
        if self.closed:
            raise RuntimeError("Session is closed")
        fmu = Path(fmu).resolve()
        key = (name, fmu, md.guid)
        inst = self._idle.pop(key, None)
        if inst is not None:
            self.reuses += 1
        else:
            if fmu not in self._folders:
                self._folders[fmu] = unpack(fmu)
            inst = open_instance(name, md, self._folders[fmu])  # FMI 2.0 or 3.0 by md.fmiVersion
            self.instantiations += 1
        self._busy[id(inst)] = key, inst
        return inst

    def release(self, instances: Sequence[Instance]) -> None:
        """Take back a run's instances: reset each for the next run, or drop it (fatal, or reset failed)."""
        for inst in instances:
            key, _ = self._busy.pop(id(inst), (None, None))
            if key is None:
                continue
            if inst.instantiated and not inst.fatal and key not in self._idle:
                try:
                    inst.reset()
                except FmiCallError as e:
                    log.debug("%s: %s; a new instance next time", inst.name, e)
                else:
                    inst.messages.clear()  # the next run's errors carry only its own messages
                    self._idle[key] = inst
                    continue
            inst.free()

    def close(self) -> None:
        """Free every instance (idle or still handed out) and remove the unpacked folders (idempotent)."""
        try:
            for inst in [*self._idle.values(), *(i for _, i in self._busy.values())]:
                inst.free()
        finally:
            self._idle.clear()
            self._busy.clear()
            remove_unpacked(list(self._folders.values()))
            self._folders.clear()
            self.closed = True

"""The orchestration layer's user-error types (the lowest module: imports nothing of ours).

:class:`SystemFileError` is the one exception type for every bad input the
loader, the checks and the exports detect, :class:`CliError` the one for a bad
option or path; the CLI prints either as one line and exits with status 2.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CliError", "SystemFileError", "SystemFileWarning"]


class SystemFileError(Exception):
    """An invalid system: the message names the file, component and variable.

    Parameters
    ----------
    message : str
        What is wrong.
    file, component, variable : str, optional
        Where.  Prefixed to the message as ``file: component.variable: ``.
    """

    def __init__(self, message: str, file: str | Path | None = None,
                 component: str | None = None, variable: str | None = None):
        self.file = str(file) if file is not None else None
        self.component = component
        self.variable = variable
        self.reason = message
        where = []
        if self.file:
            where.append(self.file)
        if component and variable:
            where.append(f"{component}.{variable}")
        elif component:
            where.append(component)
        elif variable:
            where.append(variable)
        # one line: a message built from file content must not break the CLI's one-line error
        text = ": ".join(where + [message])
        super().__init__(" ".join(text.split()) if "\n" in text or "\r" in text else text)


class CliError(Exception):
    """A bad option or output path of the command line (one line, exit status 2)."""


class SystemFileWarning(UserWarning):
    """A suspicious but runnable system (unit mismatch, unconnected inputs...)."""

"""The suite's error types (layer 0: imports nothing from the suite).

Every error a user can cause is one of these (or an ``OSError`` the command line turns into
one line naming the path): the CLI prints ``vtcsuite COMMAND: error: MESSAGE`` and exits 2.

- :class:`UsageError`: a bad command-line option or combination.
- :class:`SpecError`: an invalid spec; the message names the file, the key and the value.
- :class:`DatasetError`: a dataset (or analysis) that is missing, corrupt, does not verify, or
  belongs to another spec; the message names the folder or file.
- :class:`PluginError`: a user's plug-in (a focus measure, a cue estimator) that cannot be loaded, has
  the wrong signature, returns a non-finite value or raises; the message names the plug-in and where
  it came from. Exit status 2, like any bad input.
- :class:`WorkerLostError`: not the user's input: a worker process was killed by the system (out of
  memory, or a signal) while it rendered; exit status 4 (the committed frames stay valid).
"""

from __future__ import annotations

__all__ = ["DatasetError", "PluginError", "SpecError", "UsageError", "VtcsuiteError", "WorkerLostError"]


class VtcsuiteError(Exception):
    """Base of the errors caused by the user's input (exit status 2 at the command line)."""


class UsageError(VtcsuiteError):
    """Bad input from the user: printed as ``vtcsuite COMMAND: error: ...``, exit status 2."""


class SpecError(VtcsuiteError, ValueError):
    """Invalid spec: the message names the file, the key and the value."""


class DatasetError(VtcsuiteError, ValueError):
    """A dataset is missing, corrupt, does not verify, or does not belong to the requested spec."""


class PluginError(VtcsuiteError, ValueError):
    """A plug-in failed: it cannot be imported, breaks its extension point's contract, or raised."""


class WorkerLostError(Exception):
    """A worker process died (killed by the system) while rendering: exit status 4 at the command line."""

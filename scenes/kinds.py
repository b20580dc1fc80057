"""Spec kinds: which command reads which ``kind``, and the check every parser makes first.

A spec's ``kind`` decides its tables, so a parser checks it before anything else: a spec of another
kind fed to the wrong command would otherwise be reported as an unknown key of the first table that
differs (``render.realisations`` in a world spec), which names the symptom, not the cause.
"""

from __future__ import annotations

from collections.abc import Mapping

from vtcsuite.errors import SpecError

__all__ = ["KIND_COMMANDS", "check_spec_kind"]

#: ``kind`` (None: no ``kind`` key, a defocus spec) -> (what it is, the command that reads it).
KIND_COMMANDS = {
    None: ("a defocus spec", "vtcsuite render"),
    "scene": ("a scene spec", "vtcsuite render"),
    "sequence": ("a time-to-collision sequence spec", "vtcsuite ttc"),
    "study": ("a study spec", "vtcsuite study"),
    "world": ("a world spec", "vtcsuite navigate"),
    "stereo": ("a stereo spec", "vtcsuite stereo"),
}


def check_spec_kind(data, kind: str, source: str) -> None:
    """Raise :class:`~vtcsuite.errors.SpecError` unless ``data`` (a parsed TOML table) says ``kind = kind``.

    The message names the source, the kind found (or its absence) and the command that reads that kind:
    ``SOURCE: kind = 'scene' is not a stereo spec (a scene spec? use `vtcsuite render`)``. Anything
    that is not a table is left to the parser (whose message says so).
    """
    if not isinstance(data, Mapping):
        return
    found = data.get("kind")
    if found == kind:
        return
    shown = "missing" if found is None else repr(found)
    if found in KIND_COMMANDS:
        it, command = KIND_COMMANDS[found]
        hint = f"{it}? use `{command}`"
    else:
        known = ", ".join(repr(k) for k in KIND_COMMANDS if k is not None)
        hint = f"not a known kind: {known}, or none for a defocus spec"
    raise SpecError(f"{source}: kind = {shown} is not {KIND_COMMANDS[kind][0]} ({hint}; {KIND_COMMANDS[kind][0]} "
                    f"says kind = {kind!r})")

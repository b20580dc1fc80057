"""Renderer methods and their versions: what a dataset records, and what ``verify`` compares.

A renderer's *method* is what decides its pixels beyond the spec: the reference renderer's kernel,
the way the Mitsuba scene is built. When a method changes, datasets rendered before hold different
numbers for the same spec, so every dataset records the method its frames were made with
(``manifest["renderer_method"]`` and each frame header's ``renderer_method``), and
:func:`stale_reason` says, in one line, what changed since.

Method history (``METHODS[renderer]["history"]``, newest last) is written here, once, with what
each version changed; the modules that implement a method import its version from here (layer 0:
nothing of the suite is imported).
"""

from __future__ import annotations

__all__ = ["METHODS", "REFERENCE_SUPERSAMPLE", "method_id", "method_record", "stale_reason"]

#: Sub-pixels per pixel side of the reference renderer's disc convolution (method 2 and later).
REFERENCE_SUPERSAMPLE = 2

#: renderer -> current method version and the history of versions (version -> what it is).
METHODS = {
    "reference": {
        "version": 2,
        "history": {
            1: "pixel integrals of the bilinear texture convolved on the pixel grid with a kernel of the disc's "
               "per-cell areas (an extra pixel box: the IQM 1-7 % low at blur radii of 1-5 px, up to 14 % for "
               "periodic textures)",
            2: f"pixel integrals over a {REFERENCE_SUPERSAMPLE}x sub-pixel grid, convolved with the disc's exact "
               "transfer function, box-averaged to pixels",
        },
    },
    "mitsuba": {
        "version": 1,
        "history": {
            1: "thin-lens sensor focused at R0, box film, emitter plane with the bilinear bitmap texture; optional "
               "split halves (two seeds) for the debiased IQM",
        },
    },
}


def method_id(renderer: str) -> str:
    """``"reference/2"``: the renderer's name and its current method version."""
    return f"{renderer}/{METHODS[renderer]['version']}"


def method_record(renderer: str, **extra) -> dict:
    """What a manifest records of the method (JSON-ready): ``{"renderer", "method", "version",
    "description", **extra}`` (``extra``: the Mitsuba version and variant, the sampler, the suite's
    version)."""
    m = METHODS[renderer]
    return {"renderer": renderer, "method": method_id(renderer), "version": m["version"],
            "description": m["history"][m["version"]], **extra}


def stale_reason(renderer: str, recorded: str | None) -> str | None:
    """One line when frames of ``renderer`` recorded with method ``recorded`` (``"reference/1"``, or None
    for a dataset made before methods were recorded) differ from the current method; None when current
    (or for a renderer this module does not know)."""
    if renderer not in METHODS:
        return None
    now = METHODS[renderer]
    if recorded == method_id(renderer):
        return None
    if recorded is None and len(now["history"]) == 1:
        return None  # the method never changed: a dataset made before methods were recorded used the only one
    if recorded is None:
        return (f"made before vtcsuite recorded renderer methods (the {renderer} method may be older than the current "
                f"{method_id(renderer)}: {now['history'][now['version']]})")
    try:
        name, _, ver = recorded.partition("/")
        v = int(ver)
    except ValueError:
        return f"made by an unknown method {recorded!r} (current {method_id(renderer)})"
    if name != renderer:
        return f"its frames record method {recorded!r}, not one of the {renderer} renderer"
    if v > now["version"]:
        return f"made by {recorded}, newer than this vtcsuite's {method_id(renderer)} (upgrade vtcsuite)"
    old = now["history"].get(v, "unknown")
    return f"made by {recorded} ({old}); the current method is {method_id(renderer)} ({now['history'][now['version']]})"

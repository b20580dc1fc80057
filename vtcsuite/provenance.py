"""Renderer methods and their versions: what a dataset records, and what ``verify`` compares.

A renderer's *method* is what decides its pixels beyond the spec: the reference renderer's kernel,
the way the Mitsuba scene is built. When a method changes, datasets rendered before hold different
numbers for the same spec, so every dataset records the method its frames were made with
(``manifest["renderer_method"]`` and each frame header's ``renderer_method``), and
:func:`stale_reason` says, in one line, what changed since.

Method history (``METHODS[renderer]["history"]``, newest last) is written here, once, with what
each version changed; the modules that implement a method import its version from here (layer 0:
nothing of the suite is imported).

A spec kind whose frames hold more than the renderer's image (a scene frame's all-in-focus
channels) versions that part too (:data:`KIND_METHODS`): its frames record
``"RENDERER/V+KIND/K"`` (:func:`method_id` with ``kind``), so that a change of the kind's part makes
its older datasets stale without touching the datasets of other kinds made by the same renderer.
A render option with a method of its own (:data:`OPTION_METHODS`: ``render.spp = "auto"``, whose
convergence rule decides each frame's samples and the bias bound its header records) appends its part
the same way: ``"mitsuba/1+auto/2"``, ``"mitsuba/1+scene/2+auto/2"``.
"""

from __future__ import annotations

__all__ = ["KIND_METHODS", "METHODS", "OPTION_METHODS", "PART_METHODS", "REFERENCE_SUPERSAMPLE", "renders_auto", "SCENE_AIF_SUPERSAMPLE", "method_id", "method_record",
           "stale_reason"]

#: Sub-pixels per pixel side of the reference renderer's disc convolution (method 2 and later).
REFERENCE_SUPERSAMPLE = 2

#: Sub-samples per pixel side of a scene frame's all-in-focus image where a plate is not
#: fronto-parallel (scene method 2, :func:`vtcsuite.render.plates_reference.supersampled_pinhole`).
SCENE_AIF_SUPERSAMPLE = 8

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


#: kind -> the version and history of what a kind's frames hold beyond the renderer's image.
#: Version 1 is what frames that record no ``+KIND/K`` part were made with.
KIND_METHODS = {
    "scene": {
        "version": 2,
        "history": {
            1: "all-in-focus channels: the exact pinhole integral where every plate is fronto-parallel, else a "
               "Mitsuba pinhole render at render.aif_spp in two halves (Monte Carlo noise, aif_noise_rms)",
            2: "all-in-focus channels noise-free for every scene: the exact pinhole integral where every plate is "
               f"fronto-parallel, else a {SCENE_AIF_SUPERSAMPLE} x {SCENE_AIF_SUPERSAMPLE} sub-pixel grid per pixel, "
               "nearest plate per ray, the bilinear texture through each plate's homography (aif_supersample)",
        },
    },
}


#: A render option whose frames depend on a method of their own, beside the renderer's: ``render.spp =
#: "auto"`` (Mitsuba), where the convergence rule decides how many samples a frame gets and its header records
#: the estimated remaining bias (``iqm_bias_estimate``) that reports quote as a bound. Its frames record
#: ``"+auto/A"``; version 1 is what auto frames that record no such part were made with.
OPTION_METHODS = {
    "auto": {
        "version": 2,
        "history": {
            1: "rounds of split halves until the debiased IQM's estimated remaining bias is below target_iqm_bias; "
               "where the fitted noise-free IQM was <= 0 the bias was taken relative to the noise's own IQM, so a "
               "frame whose signal the noise hid could stop as converged with an estimate far below its bias",
            2: "as 1, but where the fitted noise-free IQM is <= 0 the remaining bias is unresolved (inf, null in the "
               "manifest): such a frame is never converged and renders to render.spp_max",
        },
    },
}

#: Every versioned part a method id may carry after the renderer's (``+NAME/V``).
PART_METHODS = {**KIND_METHODS, **OPTION_METHODS}


def renders_auto(render) -> bool:
    """Whether a spec's ``render`` table (``spec.data["render"]``, or a manifest's ``spec.render``) makes
    convergence-controlled frames, whose method ids carry the ``auto`` part: Mitsuba with ``spp = "auto"``."""
    return render.get("renderer") == "mitsuba" and render.get("spp") == "auto"


def _parts(kind: str | None, auto: bool) -> list:
    """The parts a frame of ``kind`` (and of ``render.spp = "auto"`` when ``auto``) carries, in id order."""
    return ([kind] if kind is not None and kind in KIND_METHODS else []) + (["auto"] if auto else [])


def method_id(renderer: str, kind: str | None = None, *, auto: bool = False) -> str:
    """``"reference/2"``: the renderer's name and its current method version; with a ``kind`` of
    :data:`KIND_METHODS`, ``"mitsuba/1+scene/2"`` (the kind's part appended); with ``auto`` (a frame of
    ``render.spp = "auto"``, :data:`OPTION_METHODS`), ``"mitsuba/1+auto/2"`` or ``"mitsuba/1+scene/2+auto/2"``."""
    base = f"{renderer}/{METHODS[renderer]['version']}"
    return "+".join([base, *(f"{p}/{PART_METHODS[p]['version']}" for p in _parts(kind, auto))])


def method_record(renderer: str, kind: str | None = None, *, auto: bool = False, **extra) -> dict:
    """What a manifest records of the method (JSON-ready): ``{"renderer", "method", "version",
    "description", **extra}`` (``extra``: the Mitsuba version and variant, the sampler, the suite's
    version); with a ``kind`` of :data:`KIND_METHODS`, ``method`` is :func:`method_id`'s and
    ``kind_method`` = ``{"kind", "version", "description"}`` is added; with ``auto``, ``auto_method`` =
    ``{"version", "description"}`` likewise."""
    m = METHODS[renderer]
    rec = {"renderer": renderer, "method": method_id(renderer, kind, auto=auto), "version": m["version"],
           "description": m["history"][m["version"]], **extra}
    if kind is not None and kind in KIND_METHODS:
        k = KIND_METHODS[kind]
        rec["kind_method"] = {"kind": kind, "version": k["version"], "description": k["history"][k["version"]]}
    if auto:
        a = OPTION_METHODS["auto"]
        rec["auto_method"] = {"version": a["version"], "description": a["history"][a["version"]]}
    return rec


def _part_stale(name: str, recorded_parts: dict) -> str | None:
    """A part of :func:`stale_reason`: ``recorded_parts`` maps a part's name to its recorded version."""
    now = PART_METHODS[name]
    v = recorded_parts.get(name, 1)
    if v == now["version"]:
        return None
    if v > now["version"]:
        return f"made by {name}/{v}, newer than this vtcsuite's {name}/{now['version']} (upgrade vtcsuite)"
    what = "spp = \"auto\" frames" if name == "auto" else f"{name} frames"
    return (f"its {what} were made by {name}/{v} ({now['history'].get(v, 'unknown')}); the current method is "
            f"{name}/{now['version']} ({now['history'][now['version']]})")


def stale_reason(renderer: str, recorded: str | None, kind: str | None = None, *, auto: bool = False) -> str | None:
    """One line when frames of ``renderer`` recorded with method ``recorded`` (``"reference/1"``, or None
    for a dataset made before methods were recorded) differ from the current method; None when current
    (or for a renderer this module does not know).

    ``recorded`` may carry parts (``"mitsuba/1+scene/2+auto/2"``, see :data:`KIND_METHODS` and
    :data:`OPTION_METHODS`): each is checked against its current version. With ``kind`` (the dataset's spec
    kind) a kind of :data:`KIND_METHODS` whose part is missing reads as its version 1; with ``auto`` (the spec
    renders with ``spp = "auto"``) a missing ``auto`` part reads as auto/1."""
    if renderer not in METHODS:
        return None
    base, *extra = (recorded.split("+") if recorded is not None else [None])
    parts = {}
    for part in extra:
        name, _, ver = part.partition("/")
        try:
            parts[name] = int(ver)
        except ValueError:
            return f"made by an unknown method {recorded!r} (current {method_id(renderer, kind, auto=auto)})"
        if name not in PART_METHODS:
            return f"made by an unknown method {recorded!r} (current {method_id(renderer, kind, auto=auto)})"
    reason = _renderer_stale(renderer, base)
    if reason:
        return reason
    for name in sorted(set(parts) | set(_parts(kind, auto))):
        reason = _part_stale(name, parts)
        if reason:
            return reason
    return None


def _renderer_stale(renderer: str, recorded: str | None) -> str | None:
    now = METHODS[renderer]
    if recorded == f"{renderer}/{now['version']}":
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

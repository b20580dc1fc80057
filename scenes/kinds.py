"""Spec kinds: the one table that says, per ``kind``, what reads, renders, verifies, opens, analyses and
reports it, and the check every parser makes first.

A spec's ``kind`` decides its tables, so a parser checks it before anything else: a spec of another
kind fed to the wrong command would otherwise be reported as an unknown key of the first table that
differs (``render.realisations`` in a world spec), which names the symptom, not the cause.

:data:`SPEC_KINDS` is the only place a kind string is spelled with what goes with it. The parts that
live in higher layers (parsers, renderers, frame lists, analysers) are named by reference (``module:function``) and
imported only when a command asks for them (:meth:`SpecKind.part`), so this table can sit at the bottom
of the layer map and every layer can read it. Adding a kind is one entry here plus its modules.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from vtcsuite.errors import DatasetError, SpecError, UsageError

__all__ = ["KIND_COMMANDS", "SPEC_KINDS", "SpecKind", "check_spec_kind", "dataset_kind_of", "kind_of_spec", "kind_of_spec_data",
           "wrong_dataset_kind", "wrong_spec_kind"]


@dataclass(frozen=True)
class SpecKind:
    """One kind of spec and the dataset it makes.

    ``kind``: the ``kind`` key of the spec and of its datasets' manifests (``None``: a defocus spec, no
    key); ``name``: how the suite calls it; ``what``: ``"a scene spec"``; ``command``: the command that
    reads the spec. The parts, as ``module:function`` references (``None`` where the kind has none):
    ``loader(path_or_name) -> spec``, ``parser(data, source=) -> spec`` (the spec a manifest holds),
    ``renderer(spec, out, ...)``, ``frames(spec, spec_digest) -> {key: (relative path, attributes)}``
    (every frame of its dataset with the header attributes the spec implies: what ``verify`` checks
    each frame against; a kind without it makes no dataset), ``analyser(root, ...)``.

    The rest is data: ``reader_keys``, the frame attributes whose values identify a frame (its key in
    ``frames``, in :func:`vtcsuite.datasets.open_kind` and in :mod:`vtcsuite.reader`);
    ``manifest_records``, the manifest tables besides ``frames`` that ``verify`` compares with what the
    spec implies (:data:`vtcsuite.datasets.MANIFEST_RECORDS`); ``reports``: the command that reports a
    dataset of the kind, as users should be told.
    """

    kind: str | None
    name: str
    what: str
    command: str
    loader: str
    parser: str | None = None
    renderer: str | None = None
    frames: str | None = None
    analyser: str | None = None
    reader_keys: tuple = ("frame_index",)
    manifest_records: tuple = ()
    reports: str | None = None
    #: the dotted spec keys the command line's shortcuts set (``--step-mm``, ``--textures``) where the kind has them
    shortcuts: tuple = ()
    #: whether its datasets record the renderer method (:mod:`vtcsuite.provenance`) and ``verify`` compares it
    records_method: bool = False

    @property
    def makes_datasets(self) -> bool:
        """Whether the kind renders datasets (it names their frames)."""
        return self.frames is not None

    @property
    def dataset(self) -> str:
        """``"a scene dataset"``: what its datasets are called."""
        return self.what.replace(" spec", " dataset")

    def part(self, which: str):
        """The implementation of one part (``"renderer"``, ``"frames"``, ...), imported now; a
        :class:`~vtcsuite.errors.UsageError` naming the kind when it has none."""
        import importlib

        ref = getattr(self, which)
        if ref is None:
            raise UsageError(f"{self.what} has no {which} ({self.command} reads it)")
        module, _, attr = ref.partition(":")
        return getattr(importlib.import_module(module), attr)


#: name -> :class:`SpecKind`, in the order messages list them (the defocus spec, which has no ``kind`` key, first).
SPEC_KINDS: dict[str, SpecKind] = {k.name: k for k in (
    SpecKind(None, "defocus", "a defocus spec", "vtcsuite render", "vtcsuite.scenes.spec:load_spec",
             parser="vtcsuite.scenes.spec:parse_spec", renderer="vtcsuite.render.job:render_dataset",
             frames="vtcsuite.datasets:defocus_expected_frames", analyser="vtcsuite.analysis.pipeline:analyze_dataset",
             reader_keys=("texture", "frame_index"), manifest_records=("textures", "texel"), reports="vtcsuite report",
             shortcuts=(("step_mm", "trajectory.step_mm"), ("textures", "target.textures")), records_method=True),
    SpecKind("scene", "scene", "a scene spec", "vtcsuite render", "vtcsuite.scenes.scene:load_scene_spec",
             parser="vtcsuite.scenes.scene:parse_scene_spec", renderer="vtcsuite.render.scene:render_scene_dataset",
             frames="vtcsuite.datasets:scene_expected_frames",
             analyser="vtcsuite.analysis.scene_pipeline:analyze_scene_dataset", reader_keys=("frame_index", "slice_index"),
             manifest_records=("textures", "plates"), reports="vtcsuite analyze DIR (its per-window analysis; "
             "vtcsuite dfd-report makes the scene report)", shortcuts=(("step_mm", "motion.step_mm"),),
             records_method=True),
    SpecKind("sequence", "sequence", "a time-to-collision sequence spec", "vtcsuite ttc",
             "vtcsuite.scenes.sequence:load_sequence_spec", parser="vtcsuite.scenes.sequence:parse_sequence_spec",
             renderer="vtcsuite.render.sequence:render_sequence", frames="vtcsuite.datasets:sequence_expected_frames",
             analyser="vtcsuite.analysis.ttc_pipeline:analyze_sequence", reader_keys=("frame_index",),
             reports="vtcsuite ttc DIR --out OUT"),
    SpecKind("stereo", "stereo", "a stereo spec", "vtcsuite stereo", "vtcsuite.scenes.stereo_spec:load_stereo_spec",
             parser="vtcsuite.scenes.stereo_spec:parse_stereo", renderer="vtcsuite.render.stereo_pair:render_stereo_dataset",
             frames="vtcsuite.datasets:stereo_expected_frames", reader_keys=("realisation",),
             manifest_records=("textures",), reports="vtcsuite stereo SPEC --out OUT"),
    SpecKind("study", "study", "a study spec", "vtcsuite study", "vtcsuite.scenes.study:load_study"),
    SpecKind("world", "world", "a world spec", "vtcsuite navigate", "vtcsuite.scenes.world:load_world_spec"),
    SpecKind("scene_set", "scene_set", "a scene set (a distribution of scene specs)", "vtcsuite generate",
             "vtcsuite.scenes.distribution:load_scene_set"),
)}
_BY_KIND = {k.kind: k for k in SPEC_KINDS.values()}

#: ``kind`` (None: no ``kind`` key, a defocus spec) -> (what it is, the command that reads it).
KIND_COMMANDS = {k.kind: (k.what, k.command) for k in SPEC_KINDS.values()}


def _unknown(found, source) -> SpecError:
    known = ", ".join(repr(k.kind) for k in SPEC_KINDS.values() if k.kind is not None)
    return SpecError(f"{source}: kind = {found!r} is not a spec kind (known: {known}; leave kind out for a defocus spec)")


def kind_of_spec_data(data, source: str = "<spec>") -> SpecKind:
    """The :class:`SpecKind` of a parsed spec table (no ``kind`` key: defocus); an unknown kind is a
    :class:`~vtcsuite.errors.SpecError` listing the known ones."""
    found = data.get("kind") if isinstance(data, Mapping) else None
    if not (found is None or isinstance(found, str)) or found not in _BY_KIND:
        raise _unknown(found, source)
    return _BY_KIND[found]


def kind_of_spec(spec) -> SpecKind:
    """The :class:`SpecKind` of a parsed spec: its ``kind`` attribute (a defocus spec has none)."""
    return _BY_KIND[getattr(spec, "kind", None)]


def dataset_kind_of(manifest: Mapping, source: str = "<manifest>") -> SpecKind:
    """The :class:`SpecKind` of a dataset from its manifest's ``kind`` (none: a defocus dataset)."""
    k = kind_of_spec_data(manifest, source)
    if not k.makes_datasets:
        raise _unknown(manifest.get("kind"), source)
    return k


def wrong_spec_kind(source, found: SpecKind) -> SpecError:
    """The refusal, to raise, of a spec of kind ``found`` where another kind's reader got it: the
    source, what it is and what reads it, on the command line and in Python:
    ``SOURCE: a stereo spec (kind = 'stereo'); use `vtcsuite stereo` (in Python: vtcsuite.scenes...)``."""
    loader = found.loader.replace(":", ".")
    return SpecError(f"{source}: {found.what} (kind = {found.kind!r}); use `{found.command}` (in Python: {loader})")


def wrong_dataset_kind(where, found: SpecKind, accepted) -> DatasetError:
    """The refusal of a dataset of a kind a command or reader does not take, to raise.

    ``where``: the folder as the user named it (``"--reference 'data/x'"``); ``found``: the dataset's
    kind (:func:`dataset_kind_of`); ``accepted``: the kinds taken. The message names what the folder
    holds, what was wanted and the command that reads it:
    ``DIR holds a scene dataset, not a defocus dataset: `vtcsuite analyze DIR ...` reads it``.
    """
    wanted = " or ".join(k.dataset for k in accepted)
    return DatasetError(f"{where} holds {found.dataset}, not {wanted}: `{found.reports}` reads it "
                        "(in Python, vtcsuite.reader.open_frames reads a dataset of any kind)")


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
    if (found is None or isinstance(found, str)) and found in KIND_COMMANDS:
        it, command = KIND_COMMANDS[found]
        hint = f"{it}? use `{command}`"
    else:
        known = ", ".join(repr(k) for k in KIND_COMMANDS if k is not None)
        hint = f"not a known kind: {known}, or none for a defocus spec"
    raise SpecError(f"{source}: kind = {shown} is not {KIND_COMMANDS[kind][0]} ({hint}; {KIND_COMMANDS[kind][0]} "
                    f"says kind = {kind!r})")

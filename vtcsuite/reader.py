"""The user-facing dataset reader: any vtcsuite dataset as numpy arrays with its ground truth.

One reader for every dataset kind (defocus, ``kind = "sequence"``, ``"scene"``, ``"stereo"``): it is
written over what a dataset folder holds, the manifest's frame entries (path and attributes) and
the channels the frames' EXR files hold, not over a particular kind. The on-disk format is
described in ``docs/datasets.md``.

Example::

    from vtcsuite.reader import open_frames

    reader = open_frames("data/paper")          # verifies the dataset first
    reader.channels                             # ('Y', 'Y_a', 'Y_b')
    near = reader.select(texture="pebbles", range_mm=(200.0, 400.0), channels=["Y"])
    for sample in near:                         # each EXR is read here, when its sample is used
        image = sample.channels["Y"]            # float32 (H, W)
        R_mm = sample.truth["range_mm"]         # the frame's ground truth and settings
    images, truths = near.as_arrays("Y")        # (n, H, W) float32, a list of dicts

Selection (:meth:`DatasetReader.select`) keeps the frames whose attributes match every criterion;
an empty selection is an error (``ValueError`` listing the values the frames have), so that a typo
in a texture name or a range outside the path is not mistaken for an empty dataset.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtcsuite.datasets import (
    MANIFEST,
    check_not_locked,
    dataset_snapshot,
    read_exr_header,
    read_manifest,
    require_verified,
)
from vtcsuite.errors import DatasetError
from vtcsuite.fileio import read_exr_file
from vtcsuite.scenes.kinds import SPEC_KINDS, dataset_kind_of

__all__ = ["CHANNEL_ORDER", "DatasetReader", "KEY_ATTRIBUTES", "Sample", "dataset_kind", "open_frames"]

#: Per dataset kind, the attributes whose values identify a frame (its :attr:`Sample.key`).
KEY_ATTRIBUTES = {k.name: k.reader_keys for k in SPEC_KINDS.values() if k.makes_datasets}
#: The order channels are listed in (others follow, sorted by name).
CHANNEL_ORDER = ("Y", "Y_a", "Y_b", "R", "G", "B", "depth.Z", "coc_px", "aif.Y", "aif.R", "aif.G", "aif.B")
#: Numbers given to :meth:`DatasetReader.select` match an attribute to this relative tolerance.
SELECT_REL_TOL = 1e-9


def dataset_kind(manifest: dict) -> str:
    """The kind of a dataset from its manifest: ``"defocus"`` (no ``kind`` key), ``"sequence"``, ``"scene"`` or
    ``"stereo"``."""
    return dataset_kind_of(manifest).name


def _plain(v):
    """A manifest value as a plain Python value: JSON's ``null`` (how strict JSON stores a non-finite
    number) becomes ``nan``; numpy scalars become Python numbers."""
    if v is None:
        return math.nan
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _ordered_channels(names) -> tuple:
    names = set(names)
    first = [c for c in CHANNEL_ORDER if c in names]
    return tuple(first + sorted(names - set(first)))


@dataclass
class Sample:
    """One frame of a dataset: its key, file, ground truth and (read on first use) its channels.

    Attributes
    ----------
    key : tuple
        The values of the kind's :data:`KEY_ATTRIBUTES`, e.g. ``("pebbles", 12)`` (texture, frame
        index) for a defocus frame, ``(3, 7)`` (frame index, slice index) for a scene frame.
    path : pathlib.Path
        The frame's EXR file.
    truth : dict
        The frame's manifest attributes: ground truth (``range_mm`` in mm, ``time_s`` in s,
        ``blur_radius_px`` in px, ...) and settings, numbers as Python ``float``/``int``; a
        non-finite number (stored as JSON ``null``) is ``nan`` (the EXR header holds the exact value).
    channel_names : tuple
        The channels :attr:`channels` reads.
    """

    key: tuple
    path: Path
    truth: dict
    channel_names: tuple
    _arrays: dict | None = field(default=None, repr=False, compare=False)

    @property
    def channels(self) -> dict:
        """Channel name -> float32 array ``(H, W)``; the EXR is read on first access, then kept."""
        if self._arrays is None:
            try:
                arrays, _ = read_exr_file(self.path, self.channel_names)
            except ValueError as exc:
                raise DatasetError(str(exc)) from None
            self._arrays = {c: arrays[c] for c in self.channel_names}
        return self._arrays

    def __getitem__(self, channel: str) -> np.ndarray:
        """``sample["Y"]``: one channel (see :attr:`channels`)."""
        if channel not in self.channel_names:
            raise KeyError(f"{self.path}: channel {channel!r} not selected (selected: {', '.join(self.channel_names)})")
        return self.channels[channel]


def _matches(value, want) -> bool:
    """Whether an attribute ``value`` satisfies one selection criterion (see :meth:`DatasetReader.select`)."""
    if callable(want):
        return bool(want(value))
    if isinstance(want, tuple):
        lo, hi = want
        if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value):
            return False
        return (lo is None or value >= lo) and (hi is None or value <= hi)
    if isinstance(want, (list, set, frozenset)):
        return any(_matches(value, w) for w in want)
    if isinstance(want, (int, float)) and not isinstance(want, bool):
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return False
        return value == want or math.isclose(value, want, rel_tol=SELECT_REL_TOL, abs_tol=0.0)
    return value == want


def _check_criterion(name: str, want) -> None:
    if isinstance(want, tuple):
        ok = len(want) == 2 and all(w is None or (isinstance(w, (int, float)) and not isinstance(w, bool)
                                                  and not math.isnan(w)) for w in want)
        if not ok:
            raise ValueError(f"select: {name}={want!r}: a tuple is a closed interval (lo, hi) of two numbers "
                             "(None for an open end); give a list for any of several values")
    elif isinstance(want, float) and math.isnan(want):
        raise ValueError(f"select: {name}=nan matches nothing")


def _describe_values(values: list) -> str:
    """The values an attribute takes, short: strings listed, numbers as a count and their span."""
    distinct = sorted({v for v in values if not (isinstance(v, float) and math.isnan(v))}, key=lambda v: (isinstance(v, str), v))
    if not distinct:
        return "no values"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in distinct):
        if len(distinct) <= 6:
            return ", ".join(f"{v:g}" for v in distinct)
        return f"{len(distinct)} values from {distinct[0]:g} to {distinct[-1]:g}"
    shown = ", ".join(repr(v) for v in distinct[:12])
    return shown + (f" and {len(distinct) - 12} more" if len(distinct) > 12 else "")


class DatasetReader:
    """A dataset folder opened for reading: a sequence of :class:`Sample` (see :func:`open_frames`).

    Frames come in manifest order (the order they were rendered in: texture then frame index for a
    defocus dataset); a frame listed twice (a damaged manifest) counts once, as first listed.
    ``len(reader)``, ``reader[i]`` and iteration give samples; nothing is read from an EXR file
    until a sample's :attr:`Sample.channels` is used (the channel list reads headers only).

    Attributes
    ----------
    root : pathlib.Path
        The dataset folder.
    manifest : dict
        Its manifest (``manifest.json``), schema-checked.
    kind : str
        ``"defocus"``, ``"sequence"`` or ``"scene"`` (see :func:`dataset_kind`).
    verify_result : vtcsuite.datasets.VerifyResult or None
        What verification found (None when it was skipped with ``verify=False``, or for a snapshot);
        its ``from_stamp`` says whether the verified stamp stood for the full verify.
    snapshot : bool
        Whether this reader holds a snapshot (see :func:`open_frames`).
    """

    def __init__(self, root, *, trust_damaged: bool = False, verify=True, command: str = "export",
                 snapshot: bool = False):
        self.root = Path(root)
        if verify not in (True, False, None, "full"):
            raise ValueError(f"open_frames: verify={verify!r}; give True (the verified stamp may stand for the "
                             "checksums), 'full' (every frame's checksum) or False")
        self.snapshot = bool(snapshot)
        if self.snapshot:
            # the frames committed so far, each checked against its digest; a writer may be running
            manifest, frames = dataset_snapshot(self.root)
            self.verify_result = None
        else:
            manifest = read_manifest(self.root)
            if manifest is None:
                raise DatasetError(f"{self.root}: no {MANIFEST} (not a dataset folder)")
            try:
                check_not_locked(self.root)
            except DatasetError as exc:
                raise DatasetError(f"{exc}; open_frames({str(self.root)!r}, snapshot=True) reads the frames it has "
                                   "committed so far, each checked against its SHA-256") from None
            self.verify_result = (require_verified(self.root, trust_damaged=trust_damaged, command=command,
                                                   stamp=True if verify is True else "refresh", manifest=manifest) if verify else None)
            frames = manifest["frames"]
        self.manifest = manifest
        self.kind = dataset_kind(manifest)
        key_names = KEY_ATTRIBUTES.get(self.kind, ("frame_index",))
        entries, seen = [], set()
        for e in frames:
            a = e["attributes"]
            key = tuple(_plain(a.get(k)) for k in key_names) if all(k in a for k in key_names) else (e["path"],)
            if key in seen:
                continue
            seen.add(key)
            entries.append((key, e))
        self._entries = entries
        self._selected: tuple | None = None  # channels named by select(channels=...)
        self._channel_sets: list | None = None  # per entry, the channel names its header lists

    @classmethod
    def _subset(cls, parent: DatasetReader, entries: list, channel_sets: list | None, selected) -> DatasetReader:
        new = cls.__new__(cls)
        new.root, new.manifest, new.kind, new.verify_result = parent.root, parent.manifest, parent.kind, parent.verify_result
        new.snapshot = parent.snapshot
        new._entries, new._channel_sets, new._selected = entries, channel_sets, selected
        return new

    # -- what the dataset holds ---------------------------------------------------------------
    @property
    def content_digest(self) -> str | None:
        """The manifest's digest of its own contents (what derived outputs cite)."""
        return self.manifest.get("content_digest")

    def _frame_channels(self) -> list:
        if self._channel_sets is None:
            self._channel_sets = [frozenset(c.name for c in read_exr_header(self.root / e["path"])["channels"])
                                  for _, e in self._entries]
        return self._channel_sets

    @property
    def available_channels(self) -> tuple:
        """Every channel that every frame of this selection holds (header reads only), in
        :data:`CHANNEL_ORDER`, then by name."""
        sets = self._frame_channels()
        return _ordered_channels(frozenset.intersection(*sets)) if sets else ()

    @property
    def channels(self) -> tuple:
        """The channels a sample gives: those named by ``select(channels=...)``, else :attr:`available_channels`."""
        return self._selected if self._selected is not None else self.available_channels

    @property
    def attribute_names(self) -> tuple:
        """Every attribute name the frames carry (in first-seen order): what :meth:`select` accepts."""
        names = {}
        for _, e in self._entries:
            names.update(dict.fromkeys(e["attributes"]))
        return tuple(names)

    def values(self, attribute: str) -> list:
        """The distinct values of ``attribute`` among the frames, sorted (e.g. ``values("texture")``)."""
        self._check_attribute(attribute)
        vals = {_plain(e["attributes"][attribute]) for _, e in self._entries if attribute in e["attributes"]}
        return sorted(vals, key=lambda v: (isinstance(v, str), v))

    @property
    def keys(self) -> list:
        """The frames' keys (see :attr:`Sample.key`), in order."""
        return [k for k, _ in self._entries]

    @property
    def truths(self) -> list:
        """Every frame's truth dict (see :attr:`Sample.truth`), in order; reads no EXR."""
        return [self._truth(e) for _, e in self._entries]

    @staticmethod
    def _truth(entry: dict) -> dict:
        return {k: _plain(v) for k, v in entry["attributes"].items()}

    def _check_attribute(self, name: str) -> None:
        known = self.attribute_names
        if name not in known:
            raise ValueError(f"{self.root}: no frame attribute {name!r}; the frames carry {', '.join(known)}")

    # -- selection ----------------------------------------------------------------------------
    def select(self, *, channels=None, **criteria) -> DatasetReader:
        """The frames whose attributes match every criterion, giving ``channels``.

        Parameters
        ----------
        channels : str or sequence of str, optional
            The channels each sample reads (default: every channel all frames hold).
        **criteria
            ``attribute=value`` for any frame attribute (:attr:`attribute_names`), e.g.
            ``texture="pebbles"``, ``range_mm=(200.0, 400.0)``, ``focus_distance_mm=250.0``,
            ``frame_index=[0, 5]``. A value is matched as:

            - a number: equal to a relative ``1e-9`` (:data:`SELECT_REL_TOL`); a string: equal;
            - a tuple ``(lo, hi)``: a closed interval, ``None`` for an open end (numbers, same unit);
            - a list or set: any of its values;
            - a callable: ``value -> bool``.

        Returns
        -------
        DatasetReader
            A reader over the selected frames (the same dataset; nothing is read).

        Raises
        ------
        ValueError
            An attribute or channel no frame has (the message lists the known ones), a malformed
            interval, or a selection that matches no frame (the message lists the values the frames
            have for each criterion).
        """
        for name, want in criteria.items():
            self._check_attribute(name)
            _check_criterion(name, want)
        kept = [i for i, (_, e) in enumerate(self._entries)
                if all(n in e["attributes"] and _matches(_plain(e["attributes"][n]), w) for n, w in criteria.items())]
        if not kept:
            have = "; ".join(f"{n}: {_describe_values([_plain(e['attributes'].get(n)) for _, e in self._entries])}"
                             for n in criteria)
            asked = ", ".join(f"{n}={w!r}" for n, w in criteria.items())
            raise ValueError(f"{self.root}: no frame matches {asked} (the {len(self)} frames have {have})")
        entries = [self._entries[i] for i in kept]
        sets = [self._channel_sets[i] for i in kept] if self._channel_sets is not None else None
        sub = self._subset(self, entries, sets, self._selected)
        if channels is not None:
            names = (channels,) if isinstance(channels, str) else tuple(channels)
            if not names:
                raise ValueError("select: channels=[] selects no channel")
            avail = sub.available_channels
            for c in names:
                if c not in avail:
                    partly = [s for s in sub._frame_channels() if c in s]
                    why = (f"held by only {len(partly)} of the {len(sub)} frames" if partly
                           else "no frame holds it")
                    raise ValueError(f"{self.root}: unknown channel {c!r} ({why}); the frames hold {', '.join(avail)}")
            sub._selected = tuple(dict.fromkeys(names))
        return sub

    # -- samples ------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._entries)

    def _sample(self, i: int) -> Sample:
        key, e = self._entries[i]
        return Sample(key=key, path=self.root / e["path"], truth=self._truth(e), channel_names=self.channels)

    def __getitem__(self, i) -> Sample:
        if isinstance(i, slice):
            raise TypeError("index a reader with an integer; use select() for a subset")
        n = len(self)
        j = int(i)
        if not -n <= j < n:
            raise IndexError(f"{self.root}: sample {i} out of range ({n} frames)")
        return self._sample(j % n)

    def __iter__(self) -> Iterator[Sample]:
        channels = self.channels  # header reads once, before the first sample
        for key, e in self._entries:
            yield Sample(key=key, path=self.root / e["path"], truth=self._truth(e), channel_names=channels)

    def as_arrays(self, channel: str | None = None):
        """``(images, truths)``: one channel of every frame stacked, and the frames' truth dicts.

        Parameters
        ----------
        channel : str, optional
            A channel every frame holds (default: ``Y`` if held, else the first of :attr:`channels`).

        Returns
        -------
        images : numpy.ndarray
            float32, shape ``(n, H, W)``.
        truths : list of dict
            Per frame, :attr:`Sample.truth`.
        """
        avail = self.available_channels
        if channel is None:
            channel = "Y" if "Y" in self.channels else (self.channels[0] if self.channels else None)
        if channel not in avail:
            raise ValueError(f"{self.root}: unknown channel {channel!r}; the frames hold {', '.join(avail)}")
        images, truths, shape = [], [], None
        for key, e in self._entries:
            s = Sample(key=key, path=self.root / e["path"], truth=self._truth(e), channel_names=(channel,))
            a = s.channels[channel]
            if shape is not None and a.shape != shape:
                raise ValueError(f"{s.path}: channel {channel!r} has shape {a.shape}, the frames before it {shape}; "
                                 "select frames of one size")
            shape = a.shape
            images.append(a)
            truths.append(s.truth)
        return (np.stack(images) if images else np.zeros((0, 0, 0), np.float32)), truths

    def __repr__(self) -> str:
        return f"DatasetReader({str(self.root)!r}, kind={self.kind!r}, {len(self)} frames)"


def open_frames(root, *, trust_damaged: bool = False, verify=True, command: str = "export",
                snapshot: bool = False) -> DatasetReader:
    """Open any dataset folder (defocus, sequence, scene or stereo) as a :class:`DatasetReader`.

    Parameters
    ----------
    root : str or pathlib.Path
        The dataset folder (holding ``manifest.json``).
    trust_damaged : bool, optional
        Read a dataset that does not verify (forensic use); by default one that does not verify
        cleanly (:func:`vtcsuite.datasets.require_verified`) is refused.
    verify : bool or "full", optional
        ``True`` (default): verified, but a re-open whose verified stamp matches skips the per-frame
        checksums (the stamp, written by a full verify that found the dataset clean, is keyed by the
        manifest's content digest and every file's size, mtime and inode:
        :func:`vtcsuite.datasets.verified_by_stamp`; milliseconds instead of reading every frame).
        ``"full"``: every link of the chain, every frame's bytes, whatever the stamp says (``vtcsuite
        verify`` always does this). ``False`` skips verification when the caller has just verified.
    command : str, optional
        The subcommand the refusal's message names beside ``--trust-damaged``.
    snapshot : bool, optional
        Read the frames committed so far while a writer may still be running (without it, a folder whose
        lock a writer holds is refused, naming the writer and this option): the manifest's frames and
        those of the running job's frame journal, each frame file checked against its SHA-256. The spec
        and ground-truth checks of a full verify are not made (the dataset is not at rest); ``verify``
        and ``trust_damaged`` do not apply.

    Raises
    ------
    vtcsuite.errors.DatasetError
        No manifest, a manifest that fails its schema, a folder being written (unless ``snapshot``), a
        dataset that does not verify, or in a snapshot a frame that does not match its digest.
    """
    return DatasetReader(root, trust_damaged=trust_damaged, verify=verify, command=command, snapshot=snapshot)

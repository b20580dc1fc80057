"""Extension points: one :class:`Registry` per kind of plug-in (focus measures, cue estimators, ...).

A registry maps a name to an implementation and its metadata. It is filled from three places, in
this order of precedence:

1. the suite's built-ins, registered by the module that defines them (:meth:`Registry.register`);
2. a user's code, registered at run time (``vtcsuite.register_measure(...)``, or the decorator form);
3. installed plug-in packages, through entry points in the registry's ``group`` (the packaging
   mechanism of pytest's ``pytest11`` and napari's ``napari.manifest``): a package declares, in its
   own ``pyproject.toml``::

       [project.entry-points."vtcsuite.measures"]
       dog = "dog_measure:dog_energy"

   and ``dog`` is then a measure of every command, loaded only when it is first asked for or listed.

Beside names, :meth:`Registry.resolve` accepts a reference ``package.module:function`` (imported) or
``path/to/file.py:function`` (loaded from the file, relative to the working directory), so that a
function in the user's own file works on the command line without being packaged:
``vtcsuite analyze DS --measure my_measures.py:dog``.

Every failure of a plug-in (an import error, a missing attribute, a signature or validation check
that fails) is a :class:`~vtcsuite.errors.PluginError` whose one-line message names the plug-in and
where it came from; a broken installed plug-in never prevents the others, or the built-ins, from
loading (it is reported when asked for, and listed by :meth:`Registry.broken`).

Layer 1: this module imports nothing of the suite but its error types.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from vtcsuite.errors import PluginError

__all__ = ["Plugin", "Registry", "load_reference"]

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Plugin:
    """One registered implementation.

    ``name``: what commands and files call it; ``obj``: the implementation; ``origin``: where it came
    from (``"built-in"``, ``"registered"``, ``"entry point DIST VERSION"``, ``"module pkg.mod"`` or
    ``"file PATH (sha256 ...)"``); ``ref``: the reference it was resolved from (``name`` for a
    registered one, ``pkg.mod:fn`` or ``file.py:fn`` otherwise); ``meta``: the registry's metadata
    (for a focus measure its gain exponent and whether it was declared or measured).
    """

    name: str
    obj: Any
    origin: str
    ref: str
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def builtin(self) -> bool:
        return self.origin == "built-in"

    def record(self) -> dict:
        """What a result file records of the plug-in (JSON-ready): name, ref, origin, metadata."""
        out = {"name": self.name, "ref": self.ref, "origin": self.origin}
        for k, v in self.meta.items():
            if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # a numpy scalar
                v = v.item()
            if isinstance(v, (str, int, float, bool)) or v is None:
                out[k] = v
        return out


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_reference(ref: str, *, what: str) -> tuple[Any, str]:
    """``(object, origin)`` for a reference ``package.module:attr`` or ``path/to/file.py:attr``.

    Raises :class:`PluginError` naming ``what`` (``"focus measure"``) and the reference when the
    module cannot be imported (with the import's own error), or has no such attribute.
    """
    mod_part, sep, attr = ref.rpartition(":")
    if not sep or not mod_part or not attr:
        raise PluginError(f"{what} {ref!r}: a reference is MODULE:FUNCTION or FILE.py:FUNCTION")
    if mod_part.endswith(".py") or "/" in mod_part or "\\" in mod_part:
        path = Path(mod_part).expanduser()
        if not path.is_file():
            raise PluginError(f"{what} {ref!r}: no such file {str(path)!r}")
        digest = _file_digest(path)
        mod_name = f"vtcsuite_user_{path.stem}_{digest[:12]}"
        module = sys.modules.get(mod_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(mod_name, path)
            if spec is None or spec.loader is None:
                raise PluginError(f"{what} {ref!r}: {str(path)!r} cannot be loaded as a Python module")
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module
            folder = str(path.resolve().parent)
            sys.path.insert(0, folder)  # the file may import modules beside it, as a script would
            try:
                spec.loader.exec_module(module)
            except Exception as exc:  # the user's module failed while it was imported
                del sys.modules[mod_name]
                raise PluginError(f"{what} {ref!r}: importing {str(path)!r} failed: {type(exc).__name__}: {exc}") from exc
            finally:
                if sys.path and sys.path[0] == folder:
                    del sys.path[0]
        origin = f"file {path.resolve()} (sha256 {digest[:16]})"
    else:
        try:
            module = importlib.import_module(mod_part)
        except Exception as exc:
            raise PluginError(f"{what} {ref!r}: importing module {mod_part!r} failed: {type(exc).__name__}: {exc}") from exc
        origin = f"module {mod_part}"
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(f"{what} {ref!r}: {mod_part!r} has no attribute {attr!r}") from None
    return obj, origin


class Registry(Mapping):
    """Name -> implementation, for one extension point (a read-only :class:`~collections.abc.Mapping`
    over the implementations, so ``registry["iqm"](image)`` and ``sorted(registry)`` work).

    ``what``: the human name of an entry (``"focus measure"``), used in every message; ``group``: the
    entry-point group of installed plug-ins (``"vtcsuite.measures"``); ``check(plugin) -> meta``:
    called once per implementation when it is first resolved: it raises :class:`PluginError` (or any
    exception, which is wrapped into one naming the plug-in) when the implementation does not meet
    the extension point's contract, and returns the metadata to attach (merged over what was
    declared).
    """

    def __init__(self, what: str, group: str, *, check: Callable[[Plugin], Mapping] | None = None):
        self.what = what
        self.group = group
        self._check = check
        self._entries: dict[str, Plugin] = {}
        self._eps: dict[str, Any] | None = None
        self._broken: dict[str, str] = {}
        self._resolved: dict[str, Plugin] = {}

    # -- registration -------------------------------------------------------------------------
    def register(self, name: str, obj=None, *, replace: bool = False, builtin: bool = False, **meta):
        """Register ``obj`` under ``name`` (with metadata ``meta``); used as ``register(name, fn)`` or as
        the decorator ``@register(name)``. A name already taken is a :class:`PluginError` unless
        ``replace``: a user's measure never silently shadows a built-in."""
        if not isinstance(name, str) or not _NAME.match(name) or ":" in name:
            raise PluginError(f"{self.what} name {name!r}: use letters, digits, '_', '-' and '.' (no ':')")

        def add(fn):
            if not callable(fn):
                raise PluginError(f"{self.what} {name!r}: {fn!r} is not callable")
            if name in self._entries and not replace:
                raise PluginError(f"{self.what} {name!r} is already registered ({self._entries[name].origin}); "
                                  "pass replace=True to replace it")
            self._entries[name] = Plugin(name, fn, "built-in" if builtin else "registered", name, dict(meta))
            self._resolved.pop(name, None)
            return fn

        return add if obj is None else add(obj)

    def unregister(self, name: str) -> None:
        """Remove a run-time registration (built-ins and entry points stay)."""
        p = self._entries.get(name)
        if p is None or p.builtin:
            raise PluginError(f"{self.what} {name!r} is not a run-time registration")
        del self._entries[name]
        self._resolved.pop(name, None)

    # -- entry points -------------------------------------------------------------------------
    def _entry_points(self) -> dict:
        if self._eps is None:
            try:
                eps = metadata.entry_points(group=self.group)
            except Exception as exc:  # pragma: no cover - a broken installation's metadata
                self._broken["*"] = f"reading entry points {self.group!r} failed: {exc}"
                eps = ()
            self._eps = {ep.name: ep for ep in eps}
        return self._eps

    def _from_entry_point(self, name: str) -> Plugin:
        ep = self._entry_points()[name]
        dist = getattr(ep, "dist", None)
        where = f"entry point {self.group}:{name} = {ep.value!r}" + (
            f" of {dist.metadata['Name']} {dist.version}" if dist is not None else "")
        try:
            obj = ep.load()
        except Exception as exc:
            msg = f"{self.what} {name!r} ({where}): loading failed: {type(exc).__name__}: {exc}"
            self._broken[name] = msg
            raise PluginError(msg) from exc
        meta = dict(getattr(obj, "vtcsuite_meta", {}) or {})
        return Plugin(name, obj, where, ep.value, meta)

    # -- look-up -------------------------------------------------------------------------------
    def names(self) -> list[str]:
        """Every name: built-ins and registrations first (in registration order), then installed plug-ins."""
        return list(self._entries) + sorted(n for n in self._entry_points() if n not in self._entries)

    def resolve(self, ref: str) -> Plugin:
        """The checked :class:`Plugin` for a name, an installed plug-in's name, or a reference
        ``pkg.mod:fn`` / ``file.py:fn``. Raises :class:`PluginError` (one line, naming it) otherwise."""
        if not isinstance(ref, str) or not ref:
            raise PluginError(f"{self.what} {ref!r}: give a name or MODULE:FUNCTION")
        if ref in self._resolved:
            return self._resolved[ref]
        if ref in self._entries:
            p = self._entries[ref]
        elif ":" in ref:
            obj, origin = load_reference(ref, what=self.what)
            meta = dict(getattr(obj, "vtcsuite_meta", {}) or {})
            p = Plugin(ref, obj, origin, ref, meta)
        elif ref in self._entry_points():
            p = self._from_entry_point(ref)
        else:
            raise PluginError(f"unknown {self.what} {ref!r}; choose one of {', '.join(self.names())}, or give "
                              "MODULE:FUNCTION or FILE.py:FUNCTION")
        if not callable(p.obj):
            raise PluginError(f"{self.what} {p.name!r} ({p.origin}): {type(p.obj).__name__} object is not callable")
        if self._check is not None:
            try:
                extra = self._check(p)
            except PluginError:
                raise
            except Exception as exc:
                raise PluginError(f"{self.what} {p.name!r} ({p.origin}) failed its check: {type(exc).__name__}: "
                                  f"{exc}") from exc
            p = Plugin(p.name, p.obj, p.origin, p.ref, {**p.meta, **dict(extra or {})})
        self._resolved[ref] = p
        return p

    def broken(self) -> dict[str, str]:
        """Installed plug-ins that failed to load so far: name -> the one-line reason."""
        return dict(self._broken)

    def forget(self) -> None:
        """Drop cached entry points and resolutions (after installing a plug-in in a running process)."""
        self._eps = None
        self._resolved.clear()
        self._broken.clear()

    # Mapping protocol: the implementations by name (entry points loaded on access)
    def __getitem__(self, name: str):
        if name not in self._entries and name not in self._entry_points():
            raise KeyError(name)
        return self.resolve(name).obj

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def __contains__(self, name) -> bool:
        return isinstance(name, str) and (name in self._entries or name in self._entry_points())

    def __repr__(self) -> str:
        return f"Registry({self.what!r}, group={self.group!r}, names={self.names()!r})"

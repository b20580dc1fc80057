"""Distributions of scenes (``kind = "scene_set"``): a scene spec whose numbers may be drawn at random.

A scene set is a TOML file (``scenes/dfd_random.toml``; the format in ``docs/generate.md``)::

    name = "my_set"
    kind = "scene_set"
    description = "..."

    [scene]                # a scene spec (scenes/scene.py) without name, kind and render.seed ...
    [scene.camera]
    resolution_px = [128, 128]
    fov_x_deg = 30.0
    aperture_radius_mm = {uniform = [3.0, 6.0]}        # ... where any value may be a distribution
    [scene.camera.focus_stack]                        # N slices between two distances
    slices = 5
    near_mm = {uniform = [180.0, 260.0]}
    far_mm = {log_uniform = [600.0, 1200.0]}
    spacing = "dioptre"                               # or "linear"
    [scene.background]
    texture = {choice = ["gravel", {library = "procedural"}, {files = "photos/*.png"}], weights = [1, 2, 1]}
    distance_mm = {log_uniform = [500.0, 1200.0]}
    slant_deg = [{normal = [0.0, 15.0], within = [-40.0, 40.0]}, {uniform = [-30.0, 30.0]}]
    [scene.occluders]                                 # a table: drawn occluders (an array: given ones)
    count = {integers = [0, 2]}
    texture = {library = "all"}
    distance_fraction = {uniform = [0.3, 0.8]}        # of the background's distance (or distance_mm)
    size_fraction = [{uniform = [0.15, 0.4]}, {uniform = [0.15, 0.5]}]   # of the view (or size_mm)
    centre_fraction = [{uniform = [-0.7, 0.7]}, {uniform = [-0.7, 0.7]}] # of the half view (or centre_mm)

Distribution tables (a table with one of these keys is a draw, anything else is a value):
``{uniform = [lo, hi]}``, ``{log_uniform = [lo, hi]}`` (0 < lo), ``{normal = [mean, sd], within = [lo, hi]}``
(truncated normal: ``within`` required, drawn by the inverse CDF), ``{integers = [lo, hi]}`` (both
included), ``{choice = [v, ...], weights = [w, ...]}``; for a ``texture`` also ``{library = "all" |
"procedural" | "photograph" | [names]}`` and ``{files = "GLOB or FOLDER"}`` (image files, resolved against
the spec file's folder and sorted, so the draw is reproducible; a pattern that matches nothing is an error
naming the key and the pattern), on their own or as items of a ``choice`` (one weight per item: a group
is one item, drawn uniformly within). Relative texture paths resolve against the spec file's folder and
are written absolute into the drawn scene.

Each scene ``index`` of a set drawn with seed ``S`` has its own seed, :func:`scene_seed` (a hash of
``S`` and the index, not ``S + index``); it seeds the draw and becomes the scene's ``render.seed``, so
scene ``index`` is the same scene whatever else is drawn. Every drawn scene is a plain scene spec
validated by :func:`~vtcsuite.scenes.scene.parse_scene_spec`. Geometry that cannot be valid is avoided
by construction where the spec says so in fractions (an occluder at a fraction of the background's
distance, sized and placed in fractions of the view at its depth); any other invalid draw (an occluder
behind a slanted background, a stack whose near distance is past its far one, a value outside its
key's range) is **redrawn deterministically**: draw ``k`` of a scene uses the generator seeded by
``(scene seed, k)``, at most :data:`MAX_DRAWS` times; a scene with no valid draw in :data:`MAX_DRAWS`
is an error naming the scene and the last draw's problem (its key and value; when every draw failed
with the same problem, the values drawn aside, it says so). Parameters of the distributions themselves, the structure (a
misspelt distribution, a texture name that is no library texture nor an existing file, inside a
``choice`` too) and the focus stack's fixed values and supports are checked when the set is loaded
(``SpecError`` naming the file, the key and the value), and so is the first scene (an impossible
distribution fails there). Only problems that depend on the draw are redrawn: an unknown key (drawn or
not) is reported at the first draw, and one that the first :data:`FIXED_AFTER` draws share and that names a
key no distribution sets (a fixed value out of range) at once, as the file's.
"""

from __future__ import annotations

import difflib
import glob as globmod
import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtcsuite.errors import SpecError

from .scene import SceneSpec, parse_scene_spec
from .spec import read_toml
from .textures import TEXTURES

__all__ = ["DIST_KEYS", "FIXED_AFTER", "MAX_DRAWS", "SET_FORMAT", "DrawnScene", "SceneSet", "is_scene_set", "load_scene_set",
           "parse_scene_set", "scene_seed", "summarize"]

SET_FORMAT = "vtcsuite-scene-set/1"
#: The keys that make a table a distribution, with the extra keys each allows.
DIST_KEYS = {"uniform": (), "log_uniform": (), "normal": ("within",), "integers": (), "choice": ("weights",),
             "library": (), "files": ()}
#: Draws tried per scene before the distribution is called impossible there.
MAX_DRAWS = 64
#: A problem the first this many draws of a scene share, naming a key no distribution sets, is the file's
#: (a fixed value or an unknown key): reported at once, not redrawn.
FIXED_AFTER = 3
#: Image files a ``files`` folder contributes (a glob picks any extension it names).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp", ".webp", ".gif", ".ppm", ".pgm", ".pnm",
                  ".pbm", ".jp2", ".j2k")
_OCCLUDER_KEYS = ("count", "texture", "distance_mm", "distance_fraction", "size_mm", "size_fraction", "centre_mm",
                  "centre_fraction", "texel_mm", "tiling", "offset_mm")
_STACK_KEYS = ("slices", "near_mm", "far_mm", "spacing")
_MAX_OCCLUDERS = 64


def scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index`` of a set drawn with ``seed``: the first 31 bits of
    SHA-256(``"vtcsuite-scene:<seed>:<index>"``) (a valid ``render.seed``; neighbouring indexes
    get unrelated seeds, unlike ``seed + index``)."""
    h = hashlib.sha256(f"vtcsuite-scene:{int(seed)}:{int(index)}".encode()).digest()
    return int.from_bytes(h[:8], "big") & 0x7FFFFFFF


def _fmt(v) -> str:
    return json.dumps(v) if not isinstance(v, str) else repr(v)


# -- distributions --------------------------------------------------------------------------------
@dataclass
class _Dist:
    key: str            # dotted key in the set file (scene.background.distance_mm)
    kind: str
    params: Any
    extra: dict
    items: list = field(default_factory=list)     # choice: drawable items; library/files: names
    weights: np.ndarray | None = None

    def support(self):
        """``(lo, hi)`` of a numeric draw (None for a non-numeric choice)."""
        if self.kind in ("uniform", "log_uniform", "integers"):
            return tuple(self.params)
        if self.kind == "normal":
            return tuple(self.extra["within"])
        if self.kind == "choice":
            lo = hi = None
            for it in self.items:
                s = it.support() if isinstance(it, _Dist) else ((it, it) if _is_number(it) else None)
                if s is None:
                    return None
                lo = s[0] if lo is None else min(lo, s[0])
                hi = s[1] if hi is None else max(hi, s[1])
            return lo, hi
        return None

    def draw(self, rng: np.random.Generator):
        k, p = self.kind, self.params
        if k == "uniform":
            return float(p[0] + (p[1] - p[0]) * rng.random())
        if k == "log_uniform":
            return float(math.exp(math.log(p[0]) + (math.log(p[1]) - math.log(p[0])) * rng.random()))
        if k == "integers":
            return int(rng.integers(p[0], p[1] + 1))
        if k == "normal":
            from scipy.special import ndtr, ndtri

            mean, sd = p
            lo, hi = self.extra["within"]
            a, b = float(ndtr((lo - mean) / sd)), float(ndtr((hi - mean) / sd))
            u = a + (b - a) * rng.random()
            return float(min(max(mean + sd * float(ndtri(u)), lo), hi))
        # choice, library, files: one item
        i = int(rng.choice(len(self.items), p=self.weights)) if self.weights is not None else int(
            rng.integers(0, len(self.items)))
        return _draw(self.items[i], rng)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numbers(key: str, name: str, v, n: int, source: str) -> list:
    if not isinstance(v, list) or len(v) != n or not all(_is_number(x) and math.isfinite(x) for x in v):
        raise SpecError(f"{source}: {key}.{name} = {_fmt(v)}: must be a list of {n} finite numbers")
    return [float(x) if not isinstance(x, int) else x for x in v]


def _draw(node, rng):
    if isinstance(node, _Dist):
        return node.draw(rng)
    if isinstance(node, dict):
        return {k: _draw(v, rng) for k, v in node.items()}
    if isinstance(node, list):
        return [_draw(v, rng) for v in node]
    return node


class _Compiler:
    """Turns the set file's ``[scene]`` table into a tree of values and :class:`_Dist` nodes, checking
    every distribution's parameters (``SpecError`` naming the file, the key and the value)."""

    def __init__(self, source: str, folder: Path):
        self.source, self.folder = source, folder
        self.file_lists: dict[str, list] = {}
        self.drawn: set = set()  # the dotted keys (without "scene.") whose values come from a draw

    def err(self, key, msg) -> SpecError:
        return SpecError(f"{self.source}: {key}: {msg}")

    def node(self, v, key: str, *, texture: bool = False):
        if isinstance(v, dict):
            dist = [k for k in v if k in DIST_KEYS]
            if dist:
                d = self.dist(v, key, texture=texture)
                self.drawn.add(key.removeprefix("scene."))
                return d
            self.misspelt(v, key)
            return {k: self.node(x, f"{key}.{k}", texture=(k == "texture")) for k, x in v.items()}
        if isinstance(v, list):
            return [self.node(x, f"{key}[{i}]", texture=texture) for i, x in enumerate(v)]
        if texture and isinstance(v, str):
            return self.texture_path(v, key)
        return v

    def misspelt(self, v: dict, key: str) -> None:
        """A small table none of whose keys is a distribution, one of them close to one (``{unifrm = ...}``):
        a misspelt distribution, named here rather than as a table where a value was expected."""
        extras = {e for x in DIST_KEYS.values() for e in x}
        if not 1 <= len(v) <= 2:
            return
        for k in v:
            close = difflib.get_close_matches(k, list(DIST_KEYS), n=1, cutoff=0.75)
            if close and all(o == k or o in extras for o in v):
                raise self.err(f"{key}.{k}", f"{_fmt(v)}: {k!r} is no distribution (did you mean {close[0]!r}? the "
                                             f"distributions: {', '.join(DIST_KEYS)})")

    def texture_path(self, name: str, key: str) -> str:
        if name in TEXTURES or not name:
            return name
        p = Path(name).expanduser()
        path = p if p.is_absolute() else (self.folder / p).resolve()
        if not path.is_file():
            where = "" if p.is_absolute() else f" (resolved against the spec's folder {str(self.folder)!r}: {str(path)!r})"
            close = difflib.get_close_matches(name, list(TEXTURES), n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise self.err(key, f"{name!r} is neither a library texture (the library: {', '.join(sorted(TEXTURES))}) "
                                f"nor an existing file{where}{hint}")
        return str(path)

    def dist(self, v: dict, key: str, *, texture: bool = False) -> _Dist:
        kinds = [k for k in v if k in DIST_KEYS]
        if len(kinds) > 1:
            raise self.err(key, f"{_fmt(v)} names {len(kinds)} distributions ({', '.join(kinds)}); give one")
        kind = kinds[0]
        allowed = {kind, *DIST_KEYS[kind]}
        for k in v:
            if k not in allowed:
                raise self.err(f"{key}.{k}", f"unknown key of a {kind} distribution (allowed: "
                                             f"{', '.join(sorted(allowed))})")
        p = v[kind]
        if kind in ("uniform", "log_uniform", "integers"):
            lo, hi = _numbers(key, kind, p, 2, self.source)
            if kind == "integers" and not (isinstance(p[0], int) and isinstance(p[1], int)):
                raise self.err(f"{key}.integers", f"{_fmt(p)} must be two integers [lo, hi]")
            if not lo <= hi:
                raise self.err(f"{key}.{kind}", f"{_fmt(p)}: lo must not exceed hi")
            if kind == "log_uniform" and not lo > 0:
                raise self.err(f"{key}.log_uniform", f"{_fmt(p)}: lo must be > 0 (a log-uniform draw)")
            return _Dist(key, kind, [lo, hi], {})
        if kind == "normal":
            mean, sd = _numbers(key, "normal", p, 2, self.source)
            if not sd > 0:
                raise self.err(f"{key}.normal", f"{_fmt(p)}: the standard deviation must be > 0")
            if "within" not in v:
                raise self.err(key, f"{_fmt(v)}: a normal draw needs within = [lo, hi] (it is truncated there)")
            lo, hi = _numbers(key, "within", v["within"], 2, self.source)
            if not lo < hi:
                raise self.err(f"{key}.within", f"{_fmt(v['within'])}: lo must be below hi")
            from scipy.special import ndtr

            if not float(ndtr((hi - mean) / sd)) - float(ndtr((lo - mean) / sd)) > 1e-12:
                raise self.err(f"{key}.within", f"{_fmt(v['within'])} holds no probability of normal {_fmt(p)} "
                                                "(more than 7 sd from the mean)")
            return _Dist(key, kind, [mean, sd], {"within": [lo, hi]})
        if kind == "library":
            if not texture:
                raise self.err(key, f"{_fmt(v)}: a library draw is for a texture key only")
            return self.library(p, key)
        if kind == "files":
            if not texture:
                raise self.err(key, f"{_fmt(v)}: a files draw is for a texture key only")
            return self.files(p, key)
        # choice
        if not isinstance(p, list) or not p:
            raise self.err(f"{key}.choice", f"{_fmt(p)}: must be a non-empty list")
        items = [self.node(x, f"{key}.choice[{i}]", texture=texture) for i, x in enumerate(p)]
        weights = None
        if "weights" in v:
            w = v["weights"]
            if not isinstance(w, list) or len(w) != len(p) or not all(_is_number(x) and math.isfinite(x) and x >= 0
                                                                      for x in w):
                raise self.err(f"{key}.weights", f"{_fmt(w)}: must be {len(p)} finite numbers >= 0 (one per item)")
            if not sum(w) > 0:
                raise self.err(f"{key}.weights", f"{_fmt(w)}: must not all be zero")
            weights = np.asarray(w, float) / float(sum(w))
        return _Dist(key, "choice", p, {}, items, weights)

    def library(self, p, key: str) -> _Dist:
        groups = {"all": sorted(TEXTURES), "procedural": sorted(n for n, t in TEXTURES.items() if t.kind == "procedural"),
                  "photograph": sorted(n for n, t in TEXTURES.items() if t.kind == "photograph")}
        if isinstance(p, str):
            if p not in groups:
                raise self.err(f"{key}.library", f"{p!r}: must be 'all', 'procedural', 'photograph' or a list of "
                                                 "library names")
            names = groups[p]
        elif isinstance(p, list) and p and all(isinstance(x, str) for x in p):
            bad = [x for x in p if x not in TEXTURES]
            if bad:
                raise self.err(f"{key}.library", f"{bad[0]!r} is not a library texture (the library: "
                                                 f"{', '.join(sorted(TEXTURES))})")
            names = list(p)
        else:
            raise self.err(f"{key}.library", f"{_fmt(p)}: must be 'all', 'procedural', 'photograph' or a list of names")
        return _Dist(key, "library", p, {}, names)

    def files(self, p, key: str) -> _Dist:
        if not isinstance(p, str) or not p.strip():
            raise self.err(f"{key}.files", f"{_fmt(p)}: must be a glob pattern or a folder (a string)")
        pat = Path(p).expanduser()
        pat = pat if pat.is_absolute() else self.folder / pat
        if pat.is_dir():
            found = sorted(str(q.resolve()) for q in pat.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
        else:
            # image files only, as for a folder: ``photos/*`` beside a README.txt draws the photographs
            found = sorted(str(Path(q).resolve()) for q in globmod.glob(str(pat), recursive=True)
                           if Path(q).is_file() and Path(q).suffix.lower() in IMAGE_SUFFIXES)
        if not found:
            where = f" (resolved against the spec's folder {str(self.folder)!r})" if not Path(p).is_absolute() else ""
            raise self.err(f"{key}.files", f"{p!r} matches no image file{where}")
        self.file_lists[key] = found
        return _Dist(key, "files", p, {}, found)


@dataclass(frozen=True)
class DrawnScene:
    """One drawn scene: its ``index``, ``seed`` (:func:`scene_seed`), the validated ``spec``, its raw
    ``data`` (the dict parsed), and ``draws`` (1 + the invalid draws redrawn)."""

    index: int
    seed: int
    spec: SceneSpec
    data: dict
    draws: int
    rejected: tuple = ()


def _relative_to(path: str, folder: Path) -> str:
    """``path`` relative to ``folder`` when it lies inside it (``./img/a.png``), else as it is."""
    try:
        return "./" + Path(path).relative_to(Path(folder).resolve()).as_posix()
    except ValueError:
        return path


class SceneSet:
    """A loaded scene set: ``name``, ``description``, ``source``, ``digest``; :meth:`draw` one scene.

    ``digest`` covers the set file's content and its resolved file lists (absolute paths);
    ``place_free_digest`` the same with each listed file inside the set's folder named relative to it: equal
    for the set file and its images moved together (a project folder moved or copied)."""

    def __init__(self, raw: Mapping, *, source: str, folder: Path):
        self.source = source
        self.folder = Path(folder)
        raw = dict(raw)
        for k in raw:
            if k not in ("name", "kind", "description", "scene"):
                raise SpecError(f"{source}: {k}: unknown key of a scene set (keys: name, kind, description, [scene])")
        if raw.get("kind") != "scene_set":
            raise SpecError(f"{source}: kind = {_fmt(raw.get('kind'))}: a scene set has kind = \"scene_set\"")
        name = raw.get("name")
        if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\0"):
            raise SpecError(f"{source}: name = {_fmt(name)}: must be a non-empty string without / or \\")
        self.name = name
        self.description = raw.get("description", "")
        if not isinstance(self.description, str):
            raise SpecError(f"{source}: description = {_fmt(self.description)}: must be a string")
        scene = raw.get("scene")
        if not isinstance(scene, dict):
            raise SpecError(f"{source}: scene: a scene set needs a [scene] table (the scene template)")
        for k in ("name", "kind"):
            if k in scene:
                raise SpecError(f"{source}: scene.{k} = {_fmt(scene[k])}: set by the scene set "
                                f"(each scene is named {name}-<index>); remove it")
        if isinstance(scene.get("render"), dict) and "seed" in scene["render"]:
            raise SpecError(f"{source}: scene.render.seed = {_fmt(scene['render']['seed'])}: each scene's seed comes "
                            "from --seed and its index; remove it")
        comp = _Compiler(source, self.folder)
        scene = dict(scene)
        cam = scene.get("camera")
        self._stack = None
        if isinstance(cam, dict) and "focus_stack" in cam:
            cam = dict(cam)
            fs = cam.pop("focus_stack")
            for k in ("focus_distance_mm", "focus_distances_mm"):
                if k in cam:
                    raise SpecError(f"{source}: scene.camera.{k}: give it or scene.camera.focus_stack, not both")
            if not isinstance(fs, dict):
                raise SpecError(f"{source}: scene.camera.focus_stack = {_fmt(fs)}: must be a table (slices, near_mm, "
                                "far_mm, spacing)")
            for k in fs:
                if k not in _STACK_KEYS:
                    raise SpecError(f"{source}: scene.camera.focus_stack.{k}: unknown key (keys: {', '.join(_STACK_KEYS)})")
            for k in ("slices", "near_mm", "far_mm"):
                if k not in fs:
                    raise SpecError(f"{source}: scene.camera.focus_stack.{k}: missing")
            spacing = fs.get("spacing", "dioptre")
            if spacing not in ("dioptre", "linear"):
                raise SpecError(f"{source}: scene.camera.focus_stack.spacing = {_fmt(spacing)}: must be 'dioptre' "
                                "(equal steps in 1/distance) or 'linear'")
            self._stack = {"spacing": spacing,
                           **{k: comp.node(fs[k], f"scene.camera.focus_stack.{k}") for k in ("slices", "near_mm", "far_mm")}}
            self._check_stack(fs)
            if any(isinstance(self._stack[k], _Dist) for k in ("slices", "near_mm", "far_mm")):
                comp.drawn.add("camera.focus_distances_mm")
            scene["camera"] = cam
        self._occ_gen = None
        occ = scene.get("occluders")
        if isinstance(occ, dict):
            scene.pop("occluders")
            self._occ_gen = self._occluder_generator(occ, comp)
            comp.drawn.add("occluders")  # every occluder is made by the generator
        self._template = comp.node(scene, "scene")
        self.file_lists = comp.file_lists
        self._drawn_keys = frozenset(comp.drawn)
        canon = json.dumps({"format": SET_FORMAT, "set": raw, "files": self.file_lists}, sort_keys=True,
                           separators=(",", ":"), default=str)
        self.digest = hashlib.sha256(canon.encode()).hexdigest()
        here_free = {k: [_relative_to(f, self.folder) for f in files] for k, files in self.file_lists.items()}
        #: the resolved image files per ``files`` key, those inside the set's folder relative to it (recorded by a
        #: generated set, so that a later run can say which files changed)
        self.place_free_files = here_free
        #: the set file's content alone (without the files it resolves)
        self.text_digest = hashlib.sha256(json.dumps(raw, sort_keys=True, separators=(",", ":"),
                                                     default=str).encode()).hexdigest()
        self.place_free_digest = hashlib.sha256(json.dumps(
            {"format": SET_FORMAT, "set": raw, "files": here_free}, sort_keys=True, separators=(",", ":"),
            default=str).encode()).hexdigest()
        self.draw(0, scene_seed(0, 0))  # an impossible distribution fails now, naming the last draw's key

    def _check_stack(self, fs: dict) -> None:
        """The focus stack's fixed values and the supports of its draws, at load (not one draw at a time)."""
        src, st = self.source, self._stack
        n = st["slices"]
        s = n.support() if isinstance(n, _Dist) else (n, n)
        if isinstance(n, _Dist) and n.kind not in ("integers", "choice"):
            s = None
        if s is None or not all(isinstance(x, int) and not isinstance(x, bool) for x in s) or s[0] < 1 or s[1] > 1000:
            raise SpecError(f"{src}: scene.camera.focus_stack.slices = {_fmt(fs['slices'])}: must be an integer in "
                            "[1, 1000], or an integers or choice draw of such integers")
        for k in ("near_mm", "far_mm"):
            v = st[k]
            sup = v.support() if isinstance(v, _Dist) else ((v, v) if _is_number(v) else None)
            if sup is None or not sup[0] > 0:
                raise SpecError(f"{src}: scene.camera.focus_stack.{k} = {_fmt(fs[k])}: every value must be a "
                                "distance > 0 in mm")
        sup = {k: (st[k].support() if isinstance(st[k], _Dist) else (st[k], st[k])) for k in ("near_mm", "far_mm")}
        near_lo, far_hi = sup["near_mm"][0], sup["far_mm"][1]
        if not near_lo < far_hi and not (s == (1, 1) and near_lo == far_hi):
            raise SpecError(f"{src}: scene.camera.focus_stack: near_mm = {_fmt(fs['near_mm'])} is never below far_mm = "
                            f"{_fmt(fs['far_mm'])}")

    def _drawn(self, msg: str) -> bool:
        """Whether a parse error's message may depend on the draw: it names a key a distribution sets (or
        one above or below such a key), or no key at all."""
        if "scene" in self._drawn_keys:  # the whole scene is a draw: any message may depend on it
            return True
        keys = re.findall(r"(?<![\w./])(?:scene\.)?([A-Za-z_]\w*(?:(?:\.[A-Za-z_]\w*)|\[\d+\])+)", msg)
        keys = [k for k in keys if not re.search(r"\.(toml|png|jpg|jpeg|tif|tiff|exr|bmp|json)$", k, re.I)]
        top = re.match(r"unknown key '([A-Za-z_]\w*)'", msg)  # a key (or table) of the scene's top level
        if top:
            keys = [top.group(1)]
        if not keys:
            return True
        k = re.sub(r"\[\d+\]", "", keys[0])
        for d in self._drawn_keys:
            d = re.sub(r"\[\d+\]", "", d)
            if k == d or k.startswith(d + ".") or d.startswith(k + "."):
                return True
        return False

    def _occluder_generator(self, occ: dict, comp: _Compiler) -> dict:
        src = self.source
        for k in occ:
            if k not in _OCCLUDER_KEYS:
                raise SpecError(f"{src}: scene.occluders.{k}: unknown key of the occluder distribution (keys: "
                                f"{', '.join(_OCCLUDER_KEYS)}); an array [[scene.occluders]] gives fixed occluders")
        for need in ("count", "texture"):
            if need not in occ:
                raise SpecError(f"{src}: scene.occluders.{need}: missing")
        for a, b in (("distance_mm", "distance_fraction"), ("size_mm", "size_fraction")):
            if (a in occ) == (b in occ):
                raise SpecError(f"{src}: scene.occluders: give exactly one of {a} and {b}")
        if "centre_mm" in occ and "centre_fraction" in occ:
            raise SpecError(f"{src}: scene.occluders: give at most one of centre_mm and centre_fraction")
        gen = {k: comp.node(v, f"scene.occluders.{k}", texture=(k == "texture")) for k, v in occ.items()}
        c = gen["count"]
        s = c.support() if isinstance(c, _Dist) else ((c, c) if isinstance(c, int) and not isinstance(c, bool) else None)
        if isinstance(c, _Dist) and c.kind not in ("integers", "choice"):
            s = None
        if s is None or not (isinstance(s[0], int) and isinstance(s[1], int)) or s[0] < 0 or s[1] > _MAX_OCCLUDERS:
            raise SpecError(f"{src}: scene.occluders.count = {_fmt(occ['count'])}: must be an integer, or an integers or "
                            f"choice draw of integers, in [0, {_MAX_OCCLUDERS}]")
        for k, lo_ok, hi_ok in (("distance_fraction", 0.0, 1.0), ("size_fraction", 0.0, 4.0),
                                ("centre_fraction", -4.0, 4.0)):
            if k not in gen:
                continue
            parts = gen[k] if k != "distance_fraction" else [gen[k]]
            if k != "distance_fraction" and (not isinstance(parts, list) or len(parts) != 2):
                raise SpecError(f"{src}: scene.occluders.{k} = {_fmt(occ[k])}: must be [x, y] (values or draws)")
            for i, part in enumerate(parts):
                s = part.support() if isinstance(part, _Dist) else ((part, part) if _is_number(part) else None)
                name = f"scene.occluders.{k}" + ("" if k == "distance_fraction" else f"[{i}]")
                strict_lo = k != "centre_fraction"
                if s is None or (s[0] <= lo_ok if strict_lo else s[0] < lo_ok) or \
                        (s[1] >= hi_ok if k == "distance_fraction" else s[1] > hi_ok):
                    raw_v = occ[k] if k == "distance_fraction" else occ[k][i]
                    rng_txt = {"distance_fraction": "in (0, 1): a fraction of the background's distance",
                               "size_fraction": "in (0, 4]: a fraction of the view at the occluder's depth",
                               "centre_fraction": "in [-4, 4]: a fraction of the half view at its depth"}[k]
                    raise SpecError(f"{src}: {name} = {_fmt(raw_v)}: every value must be {rng_txt}")
        return gen

    # -- drawing ------------------------------------------------------------------------------------
    def _draw_once(self, index: int, seed: int, rng) -> dict:
        data = _draw(self._template, rng)
        data = {"name": f"{self.name}-{index:05d}", "kind": "scene", **data}
        render = dict(data.get("render") or {})
        render["seed"] = int(seed)
        data["render"] = render
        if self._stack is not None:
            n = _draw(self._stack["slices"], rng)
            near, far = _draw(self._stack["near_mm"], rng), _draw(self._stack["far_mm"], rng)
            if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 1000):
                raise SpecError(f"scene.camera.focus_stack.slices = {_fmt(n)}: must be an integer in [1, 1000]")
            if not (_is_number(near) and _is_number(far) and 0 < near < far) and not (n == 1 and near == far):
                raise SpecError(f"scene.camera.focus_stack: near_mm = {_fmt(near)} must be > 0 and below far_mm = "
                                f"{_fmt(far)}")
            t = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
            if self._stack["spacing"] == "dioptre":
                d = 1.0 / (1.0 / near + t * (1.0 / far - 1.0 / near))
            else:
                d = near + t * (far - near)
            d[0], d[-1] = near, far if n > 1 else near
            data.setdefault("camera", {})
            data["camera"] = {**data["camera"], "focus_distances_mm": [float(x) for x in d]}
        if self._occ_gen is not None:
            g = self._occ_gen
            n = _draw(g["count"], rng)
            occs = [{k: _draw(v, rng) for k, v in g.items() if k != "count"} for _ in range(int(n))]
            if occs and any(k.endswith("_fraction") for k in g):
                base = parse_scene_spec({**data, "occluders": []}, source=f"{self.source} scene {index}")
                W, H, f = base.width_px, base.height_px, base.focal_length_px
                Zb = float(base.background.distance_mm)
                for o in occs:
                    if "distance_fraction" in o:
                        o["distance_mm"] = float(o.pop("distance_fraction")) * Zb
                    Z = float(o["distance_mm"])
                    if "size_fraction" in o:
                        fw, fh = o.pop("size_fraction")
                        o["size_mm"] = [float(fw) * Z * W / f, float(fh) * Z * H / f]
                    if "centre_fraction" in o:
                        fx, fy = o.pop("centre_fraction")
                        o["centre_mm"] = [float(fx) * Z * 0.5 * W / f, float(fy) * Z * 0.5 * H / f]
            data["occluders"] = occs
        return data

    def draw(self, index: int, seed: int) -> DrawnScene:
        """Scene ``index`` drawn with its seed ``seed`` (:func:`scene_seed`): the first valid of the draws
        seeded by ``(seed, 0)``, ``(seed, 1)``, ... (see the module notes); ``SpecError`` after
        :data:`MAX_DRAWS` invalid ones, naming the scene and the last problem."""
        rejected = []
        for k in range(MAX_DRAWS):
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), k])))
            label = f"{self.source} scene {index}"
            try:
                data = self._draw_once(index, seed, rng)
                spec = parse_scene_spec(data, source=label)
            except SpecError as exc:
                rejected.append(str(exc).removeprefix(f"{label}: "))
                if rejected[-1].startswith("unknown key"):  # a misspelt key, drawn or not: no draw changes it
                    raise SpecError(f"{self.source}: {_unknown_key_of_set(rejected[-1])} (fix it in the file)") from None
                if k == FIXED_AFTER - 1 and len(set(rejected)) == 1 and not self._drawn(rejected[0]):
                    # a fixed value of the file (no distribution sets the key, every draw says the same): no redraw
                    raise SpecError(f"{self.source}: {rejected[0].removeprefix('scene.')} (a fixed value of the set, "
                                    "not a draw: fix it in the file)") from None
                continue
            return DrawnScene(index, int(seed), spec, data, k + 1, tuple(rejected))
        if len({_without_numbers(r) for r in rejected}) == 1:  # the same problem, whatever value each drew
            raise SpecError(f"{self.source}: scene {index} (seed {seed}): all {MAX_DRAWS} draws of the distribution "
                            f"failed with the same problem (the last: {rejected[-1]}): its support may lie outside "
                            "the values allowed, or its values may not go with the others drawn")
        raise SpecError(f"{self.source}: scene {index} (seed {seed}): no valid scene in {MAX_DRAWS} draws of the "
                        f"distribution (it is impossible or nearly so); the last draw: {rejected[-1]}")


def _without_numbers(msg: str) -> str:
    """A message with its numbers masked: two draws' messages that differ only in the values drawn match."""
    return re.sub(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", "#", msg)


def _unknown_key_of_set(msg: str) -> str:
    """A scene spec's unknown-key message as the set file's: the key under ``scene.``, without the value drawn
    for it (the file has a distribution there)."""
    m = re.match(r"unknown key ([\w.\[\]]+) = .*? \(known in \[([\w.]+)\]: (.*)\)$", msg)
    if m:
        return f"unknown key scene.{m.group(1)} (known in [scene.{m.group(2)}]: {m.group(3)})"
    m = re.match(r"unknown key '?([\w.\[\]]+)'? = .*? \(known at the top level: (.*)\)$", msg)
    if m:
        return f"unknown key scene.{m.group(1)} (known in [scene]: {m.group(2)})"
    m = re.match(r"unknown key '([A-Za-z_]\w*)'(.*)$", msg)
    if m:
        return f"unknown key scene.{m.group(1)}{m.group(2)}"
    return msg


def parse_scene_set(raw, *, source: str = "<dict>", folder=None) -> SceneSet:
    """A scene set from a dict (parsed TOML); relative paths resolve against ``folder`` (default: the
    current directory)."""
    if not isinstance(raw, Mapping):
        raise SpecError(f"{source}: a scene set must be a table, got {type(raw).__name__}")
    return SceneSet(raw, source=source, folder=Path(folder) if folder is not None else Path.cwd())


def load_scene_set(path_or_name) -> SceneSet:
    """Load a scene-set TOML file (path or built-in name, e.g. ``dfd_random``)."""
    raw, path = read_toml(path_or_name)
    real = Path(path_or_name) if Path(path_or_name).exists() else None
    folder = (real if real is not None else Path(__file__).resolve().parent / Path(path).name).resolve().parent
    return parse_scene_set(raw, source=str(path), folder=folder)


def is_scene_set(raw: Mapping) -> bool:
    """Whether a parsed TOML document is a scene set."""
    return isinstance(raw, Mapping) and raw.get("kind") == "scene_set"


def summarize(scenes: list[DrawnScene]) -> dict:
    """Ranges of the drawn numbers (dotted key -> min, max, median over the scenes that have it) and
    counts (scene types, textures, occluders per scene, frames) of a list of drawn scenes."""
    nums: dict[str, list] = {}

    def walk(v, key):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{key}.{k}" if key else k)
        elif isinstance(v, list) and v and all(_is_number(x) for x in v) and key not in ("camera.focus_distances_mm",):
            for i, x in enumerate(v):
                nums.setdefault(f"{key}[{i}]", []).append(float(x))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                walk(x, f"{key}[]")
        elif _is_number(v):
            nums.setdefault(key, []).append(float(v))

    types: dict[str, int] = {}
    textures: dict[str, int] = {}
    occ: dict[int, int] = {}
    frames = 0
    for s in scenes:
        d = s.spec.data
        walk({k: v for k, v in d.items() if k not in ("name", "kind", "description")}, "")
        nums.setdefault("camera.focus_distances_mm[]", []).extend(s.spec.focus_distances_mm)
        nums.setdefault("slices", []).append(len(s.spec.focus_distances_mm))
        types[s.spec.scene_type] = types.get(s.spec.scene_type, 0) + 1
        for t in s.spec.texture_names():
            label = t if t in TEXTURES else Path(t).name
            textures[label] = textures.get(label, 0) + 1
        occ[len(s.spec.occluders)] = occ.get(len(s.spec.occluders), 0) + 1
        frames += len(s.spec.frame_ids())
    nums.pop("render.seed", None)
    ranges = {k: {"min": min(v), "max": max(v), "median": float(np.median(v)), "n": len(v)}
              for k, v in sorted(nums.items()) if min(v) != max(v)}
    fixed = {k: v[0] for k, v in sorted(nums.items()) if min(v) == max(v)}
    return {"scenes": len(scenes), "frames": frames, "ranges": ranges, "fixed": fixed,
            "scene_types": dict(sorted(types.items())), "textures": dict(sorted(textures.items())),
            "occluders": {str(k): v for k, v in sorted(occ.items())},
            "redraws": sum(s.draws - 1 for s in scenes),
            "redraw_reasons": _top_reasons([r for s in scenes for r in s.rejected])}


def _top_reasons(reasons: list, n: int = 3) -> list:
    counts: dict[str, int] = {}
    for r in reasons:
        key = r.split(" = ")[0].split(":")[0][:80]
        counts[key] = counts.get(key, 0) + 1
    return [{"key": k, "count": c} for k, c in sorted(counts.items(), key=lambda kv: -kv[1])[:n]]

"""Study specs (``kind = "study"``): a base defocus or scene spec and a grid, expanded into one dataset per point.

A study asks where the cue holds across a sweep: every texture x several apertures x several
focus distances x several seeds. It is a TOML file (see ``scenes/study_small.toml``):

``name``, ``description``
    as a spec's.
``base``
    the spec every point starts from: a built-in spec name (``"paper"``, ``"dfd_occlusion"``) or a path
    (relative paths are looked up beside the study file first, then from the working folder). A defocus
    spec (no ``kind``) or a scene spec (``kind = "scene"``: every point is a scene dataset, rendered as
    :func:`vtcsuite.render.scene.render_scene_dataset` renders one); a sequence, scene-set or study
    spec is refused (a random set of scenes is ``vtcsuite generate``'s).
``[overrides]``
    dotted spec keys set on the base before the grid (``trajectory.step_mm = 50.0``,
    ``"render.split_halves" = true``), validated with the point's spec.
``[grid]``
    optional non-empty lists, one axis each, expanded as their Cartesian product in this order:
    ``textures`` (one texture per dataset; without it, one dataset holds the base's textures),
    ``aperture_radius_mm`` (replaces ``camera.f_number``), ``focus_distance_mm`` (R0),
    ``resolution_px`` (widths; the height keeps the base's aspect ratio), ``seeds``
    (``render.seed``), ``renderer`` and ``spp``; then ``[grid.keys]``, any dotted keys of the base
    spec, each with its list of values (``"background.slant_deg" = [[0, 0], [0, 30]]``,
    ``"occluders.0.distance_mm" = [300.0, 400.0]``: ``array.N.key`` is the ``N``-th table of an array
    of tables). A value may not repeat within an axis. A scene base takes ``aperture_radius_mm``,
    ``focus_distance_mm``, ``seeds``, ``renderer``, ``spp`` and ``keys`` (its textures and its frame
    size are scene keys: ``background.texture``, ``camera.resolution_px``).
``[study]``
    ``analysis`` (default true: analyse every dataset and build the validity map; a study of scene
    datasets renders them only: the validity map is the defocus cue's, and ``vtcsuite analyze`` analyses a
    point's scene dataset by its windows).

Each grid point has a short stable id naming every grid axis, in the order above
(``tex=pebbles,a=8,R0=200,seed=1``; a ``[grid.keys]`` axis by its dotted key, a list value joined by
``+``: ``background.slant_deg=0+30``), and a folder name derived from it (:attr:`StudyPoint.slug`:
``tex-pebbles_a-8_R0-200_seed-1``). Every check runs on load (:func:`load_study`): unknown keys,
wrong types, empty lists, repeated values, a base that is no defocus spec, an override key that is
no spec key or is also a grid axis, and every point's own spec (a point whose spec is invalid, for
example a focus distance beyond the trajectory, is a :class:`~vtcsuite.errors.SpecError` naming
the study file, the point's id and the reason), so nothing is written for a bad study.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Dict, List, Mapping, Optional, Union

from pydantic import AfterValidator, Field

from vtcsuite.errors import SpecError

from .spec import (
    MAX_DISTANCE_MM,
    MAX_LENS_MM,
    MAX_SIDE_PX,
    MAX_SPP,
    Spec,
    SpecModel,
    What,
    choice,
    integer,
    number,
    parse_model,
    parse_spec,
    read_toml,
    text,
)

__all__ = ["GRID_AXES", "MAX_STUDY_POINTS", "Study", "StudyPlan", "StudyPoint", "load_study", "parse_study"]

#: The most grid points one study may expand into (more is a typo in a grid).
MAX_STUDY_POINTS = 10_000

#: Grid axis -> (short name in a point's id, how it is set on the base spec), in expansion order.
GRID_AXES = {
    "textures": ("tex", "textures"),
    "aperture_radius_mm": ("a", "aperture_radius_mm"),
    "focus_distance_mm": ("R0", "camera.focus_distance_mm"),
    "resolution_px": ("res", "resolution"),
    "seeds": ("seed", "seed"),
    "renderer": ("ren", "renderer"),
    "spp": ("spp", "spp"),
}
#: The dotted spec key each axis sets (an ``[overrides]`` key may not set it too).
_AXIS_KEYS = {"textures": "target.textures", "aperture_radius_mm": "camera.aperture_radius_mm",
              "focus_distance_mm": "camera.focus_distance_mm", "resolution_px": "camera.resolution_px",
              "seeds": "render.seed", "renderer": "render.renderer", "spp": "render.spp"}


def _no_repeats(v):
    seen = set()
    for x in v:
        k = json.dumps(x, default=repr)  # a TOML date or time is then refused by the point's spec, naming the key
        if k in seen:
            raise ValueError(f"must not repeat a value ({x!r} appears twice)")
        seen.add(k)
    return v


def _axis(item, what: str):
    """A non-empty list of ``item`` without repeated values."""
    return Annotated[List[item], Field(min_length=1), AfterValidator(_no_repeats), What(f"non-empty list of {what}")]


class Grid(SpecModel):
    textures: Optional[_axis(text(non_empty=True), "strings")] = None
    aperture_radius_mm: Optional[_axis(number(gt=0, le=MAX_LENS_MM), "numbers")] = None
    focus_distance_mm: Optional[_axis(number(gt=0, le=MAX_DISTANCE_MM), "numbers")] = None
    resolution_px: Optional[_axis(integer(ge=1, le=MAX_SIDE_PX), "integers (widths in px)")] = None
    seeds: Optional[_axis(integer(ge=0, lt=2**31, joint=True), "integers")] = None
    renderer: Optional[_axis(choice("mitsuba", "reference"), "strings")] = None
    spp: Optional[_axis(integer(ge=1, le=MAX_SPP), "integers")] = None
    keys: Optional[Annotated[Dict[str, _axis(Any, "values")], What("table of spec keys, each a non-empty list of "
                                                                    "values")]] = None


#: The named axes a scene base takes, and the scene key each sets.
_SCENE_AXIS_KEYS = {"aperture_radius_mm": "camera.aperture_radius_mm",
                    "focus_distance_mm": "camera.focus_distance_mm", "seeds": "render.seed",
                    "renderer": "render.renderer", "spp": "render.spp"}


class StudyOptions(SpecModel):
    analysis: Annotated[bool, What("boolean")] = True


class Study(SpecModel):
    """A validated study spec (see the module notes); :func:`load_study` expands it."""

    kind: Optional[choice("study")] = None
    name: text(non_empty=True)
    description: text() = ""
    base: text(non_empty=True)
    overrides: Annotated[Dict[str, Any], What("table of spec keys")] = Field(default_factory=dict)
    grid: Grid
    study: StudyOptions = Field(default_factory=StudyOptions)


@dataclass(frozen=True)
class StudyPoint:
    """One grid point: ``id`` (``tex=pebbles,a=8``), ``values`` (grid axis -> value) and its ``spec``."""

    id: str
    values: dict
    spec: Spec

    @property
    def slug(self) -> str:
        """The point's folder name: its id with ``=`` as ``-`` and ``,`` as ``_`` (other characters
        than letters, digits, ``.``, ``+``, ``-`` and ``_`` as ``~``)."""
        return re.sub(r"[^A-Za-z0-9.+_-]", "~", self.id.replace("=", "-").replace(",", "_")) or "base"


@dataclass(frozen=True)
class StudyPlan:
    """A loaded study: the model, where it came from, the base spec and every grid point."""

    study: Study
    source: str
    base: Union[Spec, Any]  # a defocus Spec, or a SceneSpec
    points: tuple

    @property
    def digest(self) -> str:
        """SHA-256 over the study's canonical JSON and every point's spec digest."""
        doc = {"study": self.study.model_dump(mode="json"), "points": [[p.id, p.spec.digest] for p in self.points]}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    @property
    def is_scene(self) -> bool:
        """Whether the points are scene datasets (a scene base)."""
        return getattr(self.base, "kind", None) == "scene"

    @property
    def analysis(self) -> bool:
        """Whether the study analyses its points (never for scene datasets: see the module notes)."""
        return bool(self.study.study.analysis) and not self.is_scene


def _id_value(axis: str, v) -> str:
    if isinstance(v, (list, tuple)):
        return "+".join(_id_value(axis, x) for x in v)
    if axis == "textures":
        return Path(v).stem if ("/" in v or "." in v) else v
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _flatten_tables(table: Mapping, *, max_depth: int | None = None, on_table=None) -> dict:
    """A table of TOML tables as dotted keys: ``{"trajectory": {"step_mm": 50}}`` and ``{"trajectory.step_mm": 50}``
    both give ``{"trajectory.step_mm": 50}`` (``occluders.0.distance_mm`` written unquoted nests two tables).
    A table deeper than ``max_depth`` levels below the top calls ``on_table(dotted_key, table)``, which raises."""
    flat = {}

    def walk(prefix, t, depth):
        for k, v in t.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if not isinstance(v, Mapping):
                flat[key] = v
            elif max_depth is not None and depth >= max_depth:
                on_table(key, v)
            else:
                walk(key, v, depth + 1)

    walk("", table, 0)
    return flat


def _flat_overrides(overrides: Mapping, source: str) -> dict:
    """``[overrides]`` as dotted keys (:func:`_flatten_tables`); a key three tables deep is no spec key."""
    def refuse(key, table):
        raise SpecError(f"{source}: overrides.{key} must be a value, got a table {dict(table)!r}")

    return _flatten_tables(overrides, max_depth=2, on_table=refuse)


def _load_base(base: str, source: str, study_dir: Path | None) -> Spec:
    where = Path(base)
    if study_dir is not None and not where.is_absolute() and (study_dir / where).is_file():
        where = study_dir / where
    try:
        raw, path = read_toml(where if where.exists() else base)
    except (SpecError, OSError) as exc:
        raise SpecError(f"{source}: base = {base!r}: {exc}") from None
    kind = raw.get("kind") if isinstance(raw, Mapping) else None
    if kind is not None and kind != "scene":
        hint = " (a random set of scenes: `vtcsuite generate`)" if kind == "scene_set" else ""
        raise SpecError(f"{source}: base = {base!r} ({path}) is a {kind} spec (kind = {kind!r}); a study's base must "
                        f"be a defocus spec (no kind key), e.g. 'paper', or a scene spec (kind = 'scene'){hint}")
    try:
        if kind == "scene":
            from .scene import parse_scene_spec

            return parse_scene_spec(raw, source=str(path)).check_textures()
        return parse_spec(raw, source=str(path)).check_textures()
    except (SpecError, ValueError, OSError) as exc:
        raise SpecError(f"{source}: base = {base!r}: {exc}") from None


def _flat_grid_keys(raw):
    """``[grid.keys]`` written as TOML tables (``background.slant_deg = [...]`` unquoted nests a table) as
    dotted keys, so that both spellings mean the same; anything else is left to the model's checks."""
    if not isinstance(raw, Mapping) or not isinstance(raw.get("grid"), Mapping):
        return raw
    keys = raw["grid"].get("keys")
    if not isinstance(keys, Mapping):
        return raw
    return {**raw, "grid": {**raw["grid"], "keys": _flatten_tables(keys)}}


def parse_study(raw, *, source: str = "<dict>", study_dir=None) -> StudyPlan:
    """Validate a study given as a dict (e.g. parsed TOML) and expand its grid; :class:`SpecError`
    naming ``source``, the key (or the grid point) and the value on any problem."""
    raw = _flat_grid_keys(raw)
    study = parse_model(Study, raw, source)
    base = _load_base(study.base, source, Path(study_dir) if study_dir is not None else None)
    scene = getattr(base, "kind", None) == "scene"
    overrides = _flat_overrides(study.overrides, source)
    axes = [(a, getattr(study.grid, a)) for a in GRID_AXES if getattr(study.grid, a) is not None]
    if scene:
        hints = {"textures": "background.texture or occluders.N.texture", "resolution_px": "camera.resolution_px"}
        for a, _ in axes:
            if a not in _SCENE_AXIS_KEYS:
                raise SpecError(f"{source}: grid.{a} is an axis of a defocus base; base = {study.base!r} is a scene "
                                f"spec, whose {a.replace('_px', '')} is a scene key: give it in [grid.keys] "
                                f"({hints[a]})")
    set_by = {(_SCENE_AXIS_KEYS if scene else _AXIS_KEYS)[a]: f"grid.{a}" for a, _ in axes}
    if "aperture_radius_mm" in dict(axes) and not scene:
        set_by["camera.f_number"] = "grid.aperture_radius_mm"
    keys = dict(study.grid.keys or {})
    for k in keys:
        if k in set_by:
            raise SpecError(f"{source}: grid.keys.{k} is also set by the grid axis {set_by[k]}; give it in one place")
        set_by[k] = f"grid.keys.{k}"
    for key in overrides:
        if key in set_by:
            raise SpecError(f"{source}: overrides.{key} = {overrides[key]!r} is also set by the grid axis "
                            f"{set_by[key]}; give it in one place")
    n = 1
    for _, values in [*axes, *keys.items()]:
        n *= len(values)
    if n > MAX_STUDY_POINTS:
        sizes = " x ".join(f"{len(v)} {a}" for a, v in [*axes, *keys.items()])
        raise SpecError(f"{source}: [grid] expands into {n} points ({sizes}); the limit is {MAX_STUDY_POINTS}")
    try:
        start = base.with_overrides(overrides) if overrides else base
    except (SpecError, ValueError) as exc:
        raise SpecError(f"{source}: [overrides] {dict(overrides)!r} on base {study.base!r}: {exc}") from None
    points, slugs = [], {}
    for combo in itertools.product(*[values for _, values in axes], *keys.values()):
        named = dict(zip([a for a, _ in axes], combo[:len(axes)]))
        keyed = dict(zip(keys, combo[len(axes):]))
        values = {**named, **keyed}
        pid = ",".join([f"{GRID_AXES[a][0]}={_id_value(a, v)}" for a, v in named.items()]
                       + [f"{k}={_id_value(k, v)}" for k, v in keyed.items()])
        dotted, kw = {}, {}
        if scene and "aperture_radius_mm" in named:  # the axis replaces the base's lens, as for a defocus base
            dotted["camera.f_number"] = None
        if scene and "focus_distance_mm" in named:  # one focus distance replaces the base's stack
            dotted["camera.focus_distances_mm"] = None
        for a, v in named.items():
            target = _SCENE_AXIS_KEYS[a] if scene else GRID_AXES[a][1]
            if a == "textures":
                kw["textures"] = [v]
            elif "." in target:
                dotted[target] = v
            else:
                kw[target] = v
        dotted.update(keyed)
        try:
            spec = start.with_overrides(dotted, **kw)
        except (SpecError, ValueError) as exc:
            raise SpecError(f"{source}: grid point {pid or 'base'}: {exc}") from None
        point = StudyPoint(pid, values, spec)
        if point.slug in slugs:
            raise SpecError(f"{source}: grid points {slugs[point.slug]!r} and {pid!r} share the folder name "
                            f"{point.slug!r} (two values that print alike, such as 1 and 1.0, or two textures of "
                            "one file stem?); change one")
        slugs[point.slug] = pid
        points.append(point)
    return StudyPlan(study, source, base, tuple(points))


def load_study(path_or_name) -> StudyPlan:
    """Load, validate and expand a TOML study (a path, or a built-in name such as ``study_small``)."""
    raw, path = read_toml(path_or_name)
    if isinstance(raw, Mapping) and raw.get("kind") not in (None, "study"):
        raise SpecError(f"{path}: a {raw.get('kind')} spec (kind = {raw.get('kind')!r}), not a study "
                        "(`vtcsuite study` reads a study spec: base, [grid], [study])")
    real = Path(path_or_name) if Path(path_or_name).exists() else None
    study_dir = real.parent if real is not None else Path(__file__).resolve().parent
    return parse_study(raw, source=str(path), study_dir=study_dir)

"""Experiment specs: TOML files validated on load into a frozen :class:`Spec`.

A spec has five tables (see ``scenes/paper.toml`` for a commented example):

``[camera]``
    ``resolution_px = [width, height]``; ``fov_x_deg`` (horizontal field of view) *or*
    ``focal_length_mm`` with ``sensor_width_mm``; ``aperture_radius_mm`` *or* ``f_number`` (with
    ``focal_length_mm``: radius = focal / (2 N)); ``focus_distance_mm`` (R0); ``pixel_filter``
    (``"box"``: the pixel integrates the irradiance over its square, which the reference renderer
    reproduces exactly; ``"gaussian"`` allowed for Mitsuba only).
``[target]``
    ``textures`` (library names or image paths), ``size_mm`` (plane side; default: covers the
    field of view at the farthest distance with 10 % margin), ``texel_mm`` (default: half a pixel
    footprint at the nearest distance), ``slant_deg = [about_x, about_y]`` (default
    fronto-parallel), ``illumination`` (``"emissive"``: the texture is the radiance of an area
    emitter; ``"diffuse"``: the texture is the albedo of a diffuse plane under a uniform
    environment), ``radiance`` (scale), ``tiling`` (``"mirror"``, ``"repeat"`` or ``"none"``: how
    each source image covers the plane, see :mod:`vtcsuite.scenes.textures`; default: ``"repeat"``
    for procedural library textures, ``"mirror"`` for photographs and files; ``"none"`` is refused
    when an image cannot cover the view plus blur at the farthest distance), ``offset_mm = [dx, dy]``
    (default ``[0, 0]``: the centre of the source image is at the view centre; otherwise the point
    ``dx`` mm along the image's columns and ``dy`` mm along its rows from that centre is).
``[trajectory]``
    ``start_mm``, ``stop_mm``, ``step_mm`` (distances visited, start to stop); the time base:
    ``speed_mm_s`` (initial speed along the path) *or* ``dt_s`` (frame interval at the initial
    speed); optional ``accel_mm_s2`` (constant change of speed along the path, so that the TVTC is
    also tested with R_ddot != 0).
``[render]``
    ``renderer`` (``"mitsuba"`` or ``"reference"``), ``variant`` (``"auto"`` or a Mitsuba variant),
    ``spp``, ``sampler``, ``seed``, ``split_halves`` (Mitsuba: render each frame as two independent
    half-budget images, stored as channels ``Y_a`` and ``Y_b`` beside their mean ``Y``, so that the
    analysis can cancel the 1/spp Monte Carlo bias of the IQM). ``spp = "auto"`` (Mitsuba with
    ``split_halves``) renders in rounds until the estimated relative bias of the debiased IQM is below
    ``target_iqm_bias`` (default 0.01) or ``spp_max`` (default 4096) is reached; ``spp_round``
    (default 16, a count on the multijitter fast path: see AUTO_SPP_DEFAULTS) is the sample count of each
    half image of one round.
``[iqm]``
    ``Lc``, ``Lr``, ``window_fraction``: the analysis window, checked against the resolution.

Unknown keys, wrong types, non-finite numbers (TOML allows ``nan`` and ``inf``) and out-of-range
values raise :class:`SpecError`, whose message names the file, the key (``table.key``) and the
value. The bounds keep the work finite: at most 16384 px per side and 64 Mpx per frame, at most
100000 frames per dataset (textures x distances), physical ranges for lengths and rates.

The spec is a pydantic v2 model (``extra="forbid"``, strict types: no str -> int coercion, a
boolean is not a number) with attribute access (``spec.camera.focus_distance_mm``); ``spec.data``
is the same spec as plain dicts with defaults filled in. :meth:`Spec.with_overrides` is the one
override mechanism (dotted keys, re-validated); :meth:`Spec.json_schema` gives the JSON Schema.
The digest covers the textures' content (:func:`~vtcsuite.scenes.textures.texture_sha256`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Annotated, Any, Callable, ClassVar, Dict, List, Mapping, Optional, Union, get_args

import tomllib
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
    model_validator,
)

from vtcsuite.errors import SpecError
from vtcsuite.imaging import blur_radius, focal_length_px

from .kinds import kind_of_spec_data, wrong_spec_kind
from .textures import (
    TEXTURES,
    TILINGS,
    check_texture,
    default_tiling,
    texel_size_mm,
    texture_info,
    texture_key,
    texture_sha256,
    texture_files,
    texture_size_texels,
)

__all__ = ["AUTO_SPP_DEFAULTS", "CameraProperties", "MAX_FRAMES", "MAX_PIXELS", "MAX_SIDE_PX", "SCENES_DIR", "Spec", "SpecBase", "SpecError", "SpecModel",
           "What", "apply_overrides", "builtin_spec_path", "check_lens_choices", "check_texture_keys", "resolve_texture_paths", "looks_like_path", "with_texture_files", "choice", "drop_nones",
           "exactly_one_of", "frame_count", "integer",
           "load_spec", "number", "parse_model", "parse_spec", "read_toml", "resolution", "text", "vector"]

SCENES_DIR = Path(__file__).resolve().parent

MITSUBA_SAMPLERS = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")
MITSUBA_VARIANTS = ("auto", "scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb")

#: Bounds on the work one spec may ask for (checked before anything is built or written).
MAX_SIDE_PX = 16384
MAX_PIXELS = 64 * 1024 * 1024  # 64 Mpx per frame
MAX_FRAMES = 100_000  # frames per dataset (textures x distances, or a sequence's frames)
MAX_TIME_S = 1e7  # the longest path (4 months: more is a typo); float32 headers still resolve 1 s there
MAX_SPP = 1 << 20
# Physical ranges (mm, mm/s, ...): wide enough for any bench or field set-up, narrow enough that
# every derived number (plane size, texel count, JSON) stays finite and ordinary.
MAX_DISTANCE_MM = 1e7  # 10 km
MAX_LENS_MM = 1e4
MAX_SIZE_MM = 1e6
TEXEL_RANGE_MM = (1e-4, 1e3)
MAX_SPEED_MM_S = 1e6
MAX_ACCEL_MM_S2 = 1e6
MAX_DT_S = 1e4
MAX_RADIANCE = 1e6


# -- field types ----------------------------------------------------------------------------------
class What:
    """Annotation marker: how a field's type reads in messages ("number", "[U, V, W] of numbers")."""

    def __init__(self, text: str):
        self.text = text


def _g(x) -> str:
    """A bound as it reads in a message: 0, 180, 1048576, 0.0001, 1e+07."""
    return str(x) if isinstance(x, int) else f"{x:g}"


def _bounds_check(gt=None, ge=None, lt=None, le=None, *, joint=False) -> Callable:
    """A check raising ``ValueError("must be ...")``: nan/inf first, then the lower bound, then the
    upper one; ``joint`` states both bounds at once (``in (0, 180)``) as the spec always has."""
    lo = ("(", gt) if gt is not None else ("[", ge) if ge is not None else None
    hi = (")", lt) if lt is not None else ("]", le) if le is not None else None
    joint_desc = f"in {lo[0]}{_g(lo[1])}, {_g(hi[1])}{hi[0]}" if (joint and lo and hi) else None

    def check(v):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError("must be a finite number")
        for ok, desc in ((gt is None or v > gt, f"> {_g(gt)}" if gt is not None else ""),
                         (ge is None or v >= ge, f">= {_g(ge)}" if ge is not None else ""),
                         (lt is None or v < lt, f"< {_g(lt)}" if lt is not None else ""),
                         (le is None or v <= le, f"<= {_g(le)}" if le is not None else "")):
            if not ok:
                raise ValueError(f"must be {joint_desc or desc}")
        return v

    return check


def _schema_bounds(gt=None, ge=None, lt=None, le=None) -> dict:
    names = {"exclusiveMinimum": gt, "minimum": ge, "exclusiveMaximum": lt, "maximum": le}
    return {k: v for k, v in names.items() if v is not None}


def number(*, gt=None, ge=None, lt=None, le=None, joint=False, what="number"):
    """A finite int or float (not a bool, not a string) within the given bounds."""
    return Annotated[Union[StrictInt, StrictFloat], AfterValidator(_bounds_check(gt, ge, lt, le, joint=joint)),
                     What(what), Field(json_schema_extra=_schema_bounds(gt, ge, lt, le))]


def integer(*, gt=None, ge=None, lt=None, le=None, joint=False, what="integer"):
    """An int (not a bool, not a float) within the given bounds."""
    return Annotated[StrictInt, AfterValidator(_bounds_check(gt, ge, lt, le, joint=joint)), What(what),
                     Field(json_schema_extra=_schema_bounds(gt, ge, lt, le))]


def choice(*options: str):
    """A string, one of ``options``."""
    def check(v):
        if v not in options:
            raise ValueError(f"must be one of {', '.join(options)}")
        return v

    return Annotated[StrictStr, AfterValidator(check), What("string"), Field(json_schema_extra={"enum": list(options)})]


def text(*, non_empty=False):
    def check(v):
        if non_empty and v.strip() == "":
            raise ValueError("must be non-empty")
        return v

    return Annotated[StrictStr, AfterValidator(check), What("string")]


def vector(item, n: int, what: str):
    """A list of exactly ``n`` items of type ``item``."""
    return Annotated[List[item], Field(min_length=n, max_length=n), What(what)]


def resolution(min_side: int):
    """``[width, height]`` in px: each side in [min_side, 16384], at most 64 Mpx in all."""
    def check(v):
        if v[0] * v[1] > MAX_PIXELS:
            raise ValueError(f"must have at most {MAX_PIXELS} px per frame (64 Mpx)")
        return v

    side = integer(ge=min_side, le=MAX_SIDE_PX)
    return Annotated[List[side], Field(min_length=2, max_length=2), AfterValidator(check),
                     What("[width, height] of integers")]


class SpecModel(BaseModel):
    """Base of every spec table: frozen, unknown keys refused, no type coercion."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, validate_default=False)


# -- ValidationError -> SpecError -----------------------------------------------------------------
_TYPE_ERRORS_FIRST = ("extra_forbidden", "model_type", "model_attributes_type", "dict_type")


def _field(model, name):
    f = model.model_fields.get(name) if isinstance(model, type) and issubclass(model, BaseModel) else None
    return f


def _what(field) -> str:
    """The field's :class:`What` text, also where it sits inside ``Optional[Annotated[...]]``."""
    found = [m.text for m in field.metadata if isinstance(m, What)]
    todo = [field.annotation]
    while todo and not found:
        t = todo.pop()
        found += [m.text for m in getattr(t, "__metadata__", ()) if isinstance(m, What)]
        todo += [a for a in get_args(t) if a is not type(None)]
    return found[0] if found else "value"


def _is_table(field) -> bool:
    return isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel)


def _table_list_item(field):
    """The model of a field typed ``List[SpecModel]`` (a TOML array of tables, ``[[name]]``), or None."""
    t = field.annotation
    args = [a for a in get_args(t) if a is not type(None)] if t is not None else []
    if getattr(t, "__origin__", None) is list or (args and getattr(args[0], "__origin__", None) is list):
        inner = get_args(t if getattr(t, "__origin__", None) is list else args[0])
        if inner and isinstance(inner[0], type) and issubclass(inner[0], BaseModel):
            return inner[0]
    return None


def _message(cls, err: dict, raw, source: str) -> str:
    """Today's message for one pydantic error: file, ``table.key`` (``name[i].key`` in an array of
    tables), value."""
    loc = [p for p in err["loc"]]
    etype = err["type"]
    if not loc:  # a cross-field check of the whole spec
        return f"{source}: {err['ctx']['error'] if 'ctx' in err and 'error' in err['ctx'] else err['msg']}"
    field = _field(cls, loc[0])
    if field is None:  # unknown top-level key
        known = ", ".join(sorted(cls.model_fields))
        return f"{source}: unknown key {loc[0]!r} = {raw.get(loc[0])!r} (known at the top level: {known})"
    item = _table_list_item(field)
    if item is not None and len(loc) >= 3 and isinstance(loc[1], int):
        entries = raw.get(loc[0]) or []
        entry = entries[loc[1]] if isinstance(entries, list) and loc[1] < len(entries) else {}
        entry = entry if isinstance(entry, Mapping) else {}
        where = f"{loc[0]}[{loc[1]}]"
        key = loc[2]
        if key not in item.model_fields:
            return (f"{source}: unknown key {where}.{key} = {entry.get(key)!r} "
                    f"(known in [[{loc[0]}]]: {', '.join(item.model_fields)})")
        field, dotted, value, rest = item.model_fields[key], f"{where}.{key}", entry.get(key), loc[3:]
        if etype == "missing":
            return f"{source}: missing required key {dotted}"
        if etype == "value_error":
            msg = str(err["ctx"]["error"])
            if rest and isinstance(rest[0], int):
                return f"{source}: {dotted}[{rest[0]}] {msg}, got {err['input']!r}"
            return f"{source}: {dotted} {msg}, got {value!r}"
        return f"{source}: {dotted} must be {_a(_what(field))}, got {value!r}"
    if item is not None and len(loc) == 2 and isinstance(loc[1], int):
        return f"{source}: {loc[0]}[{loc[1]}] must be a table, got {err.get('input')!r}"
    if _is_table(field):
        table, section = loc[0], raw.get(loc[0])
        if len(loc) == 1:
            if etype in ("model_type", "model_attributes_type", "dict_type"):
                return f"{source}: {table} must be a table, got {section!r}"
            return f"{source}: {err['ctx']['error'] if 'ctx' in err and 'error' in err['ctx'] else err['msg']}"
        sub = field.annotation
        key = loc[1]
        if key not in sub.model_fields:
            return (f"{source}: unknown key {table}.{key} = {section.get(key)!r} "
                    f"(known in [{table}]: {', '.join(sub.model_fields)})")
        field, dotted, value, rest = sub.model_fields[key], f"{table}.{key}", section.get(key), loc[2:]
    else:
        dotted, value, rest = loc[0], raw.get(loc[0]), loc[1:]
    if etype == "missing":
        return f"{source}: missing required key {dotted}"
    if etype == "value_error":
        msg = str(err["ctx"]["error"])
        if rest and isinstance(rest[0], int):  # one item of a list
            return f"{source}: {dotted}[{rest[0]}] {msg}, got {err['input']!r}"
        return f"{source}: {dotted} {msg}, got {value!r}"
    return f"{source}: {dotted} must be {_a(_what(field))}, got {value!r}"


def _a(what: str) -> str:
    """``what`` with its indefinite article ("a number", "an integer", "an array of tables")."""
    return f"{'an' if what[:1].lower() in 'aeiou' else 'a'} {what}"


def parse_model(cls, raw, source: str):
    """Validate ``raw`` (a dict, e.g. parsed TOML) as ``cls``; a :class:`SpecError` with today's
    message (the first problem) on failure. Missing tables count as empty (so that a missing table
    reports its first missing required key)."""
    if not isinstance(raw, Mapping):
        raise SpecError(f"{source}: a spec must be a table, got {type(raw).__name__}")
    raw = dict(raw)
    for name, field in cls.model_fields.items():
        if _is_table(field) and name not in raw:
            raw[name] = {}
    try:
        return cls.model_validate(raw)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        errors.sort(key=lambda e: 0 if e["type"] in _TYPE_ERRORS_FIRST else 1)
        raise SpecError(_message(cls, errors[0], raw, source)) from None


# -- overrides ----------------------------------------------------------------------------------------
def _dotted(key) -> str:
    return ".".join(key) if isinstance(key, tuple) else str(key)


def apply_overrides(spec, overrides: Mapping, parse: Callable):
    """A re-validated copy of ``spec`` with ``overrides`` (dotted keys ``table.key``; ``(table, key)``
    tuples are read as the same; ``array.N.key`` for the ``N``-th table, from 0, of an array of tables such
    as a scene's ``[[occluders]]``) set; an unknown key or an index past the array is a :class:`SpecError`
    naming it."""
    cls = type(spec)
    d = spec.data
    given = {}
    for key, v in overrides.items():
        dotted = _dotted(key)
        parts = dotted.split(".")
        field = _field(cls, parts[0])
        item = _table_list_item(field) if field is not None else None
        if len(parts) == 1 and field is not None and not _is_table(field):
            d[parts[0]] = v
        elif len(parts) == 2 and field is not None and _is_table(field) and parts[1] in field.annotation.model_fields:
            d[parts[0]][parts[1]] = v
        elif len(parts) == 3 and item is not None and parts[1].isdigit() and parts[2] in item.model_fields:
            tables = d.get(parts[0]) or []
            i = int(parts[1])
            if i >= len(tables):
                raise SpecError(f"{spec.source}: override {dotted!r}: {parts[0]} holds {len(tables)} table(s) "
                                f"(indexes 0 to {len(tables) - 1}), no table {i}" if tables else
                                f"{spec.source}: override {dotted!r}: the spec has no {parts[0]}")
            tables[i][parts[2]] = v
        else:
            known = [k for k, f in cls.model_fields.items() if not _is_table(f)]
            known += [f"{k}.{sub}" for k, f in cls.model_fields.items() if _is_table(f)
                      for sub in f.annotation.model_fields]
            known += [f"{k}.N.{sub}" for k, f in cls.model_fields.items() if _table_list_item(f) is not None
                      for sub in _table_list_item(f).model_fields]
            raise SpecError(f"{spec.source}: unknown override {dotted!r} (known: {', '.join(known)})")
        given[dotted] = v
    merged = {**spec._overrides, **given}
    label = ", ".join(f"{k}={v!r}" for k, v in merged.items())
    out = parse(d, source=f"{spec._origin} (with overrides: {label})" if merged else spec._origin)
    out._origin, out._overrides = spec._origin, merged
    return out


def with_texture_files(method):
    """A spec method that reads textures does so through the spec's own texture files
    (:meth:`SpecBase.bind_texture_files`: a dataset's stored copies), whatever else this process has open."""
    import functools

    @functools.wraps(method)
    def wrapped(self, *args, **kwargs):
        files = getattr(self, "_texture_files", None)
        if not files:
            return method(self, *args, **kwargs)
        with texture_files(files):
            return method(self, *args, **kwargs)

    return wrapped


class SpecBase(SpecModel):
    """What both spec kinds share: source, ``.data``, digest over the canonical JSON, overrides."""

    _origin: str = PrivateAttr("<dict>")
    _label: str = PrivateAttr("<dict>")
    _overrides: dict = PrivateAttr(default_factory=dict)
    _textures_sha256: Optional[dict] = PrivateAttr(None)
    _texture_files: dict = PrivateAttr(default_factory=dict)

    def bind_texture_files(self, files: Mapping[str, str]):
        """Read file texture ``name``'s bytes from ``files[name]`` in this spec's own texture look-ups (its
        digest, records, frame attributes): a dataset's recorded spec bound to the copies the dataset
        stores (:mod:`vtcsuite.scenes.texture_store`). Returns the spec."""
        self._texture_files = {str(k): str(v) for k, v in files.items()}
        self._textures_sha256 = None
        return self

    @property
    def texture_files(self) -> Dict[str, str]:
        """The files this spec's file textures are read from where bound (:meth:`bind_texture_files`)."""
        return dict(self._texture_files)

    @property
    def source(self) -> str:
        """Where the spec came from (the file path), with ``(with overrides: k=v, ...)`` if any."""
        return self._label

    @property
    def data(self) -> Dict[str, Any]:
        """The full spec with defaults filled in, as plain dicts and lists (a fresh copy)."""
        return self.model_dump(exclude_none=True)

    @classmethod
    def json_schema(cls) -> dict:
        """The JSON Schema of the spec's TOML/JSON form."""
        return cls.model_json_schema()

    def texture_names(self) -> list:
        raise NotImplementedError

    @property
    @with_texture_files
    def textures_sha256(self) -> Dict[str, str]:
        """Texture name -> SHA-256 of its content (:func:`texture_sha256`), computed once."""
        if self._textures_sha256 is None:
            self._textures_sha256 = {t: texture_sha256(t) for t in self.texture_names()}
        return dict(self._textures_sha256)

    def to_json(self) -> str:
        """Canonical JSON the digest is taken over: ``.data`` plus the textures' content digests."""
        return json.dumps({**self.data, "textures_sha256": self.textures_sha256}, sort_keys=True,
                          separators=(",", ":"))

    @property
    def digest(self) -> str:
        """SHA-256 of :meth:`to_json`: the full spec (defaults included) and its textures' content."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @with_texture_files
    def check_textures(self):
        """Open and decode every file texture now (``SpecError`` naming the texture and the problem),
        and take the textures' content digests at this moment (the content the spec was checked on)."""
        sha = {}
        for t in self.texture_names():
            try:
                check_texture(t)
                sha[t] = texture_sha256(t)
            except (OSError, ValueError) as exc:
                raise SpecError(f"{self.source}: texture {t!r}: {exc}") from None
        self._textures_sha256 = sha
        return self


def check_texture_keys(textures, source_key: str):
    """Refuse two textures that would share a frame folder (:func:`texture_key`) or one file given
    under two spellings."""
    seen: Dict[str, str] = {}
    for t in textures:
        k = texture_key(t)
        if k in seen:
            raise ValueError(f"{source_key} {seen[k]!r} and {t!r} would share the frame folder {k!r}")
        seen[k] = t
    files: Dict[str, str] = {}
    for t in textures:
        if "/" in t or os.sep in t or Path(t).suffix:
            r = os.path.realpath(t)
            if r in files:
                raise ValueError(f"{source_key} {files[r]!r} and {t!r} are the same file ({r})")
            files[r] = t


# -- the defocus spec -----------------------------------------------------------------------------------
def _textures_check(v):
    if len(v) < 1:
        raise ValueError("must be non-empty")
    if len(set(v)) != len(v):
        raise ValueError("must not repeat a texture")
    if len(v) > 1000:
        raise ValueError("must list at most 1000 textures")
    return v


Positive = number(gt=0)
Length = number(gt=0, le=MAX_DISTANCE_MM)
LensMM = number(gt=0, le=MAX_LENS_MM)
TexelMM = number(ge=TEXEL_RANGE_MM[0], le=TEXEL_RANGE_MM[1])


class Camera(SpecModel):
    resolution_px: resolution(1)
    fov_x_deg: Optional[number(gt=0, lt=180, joint=True)] = None
    focal_length_mm: Optional[LensMM] = None
    sensor_width_mm: Optional[LensMM] = None
    aperture_radius_mm: Optional[LensMM] = None
    f_number: Optional[number(gt=0, le=1000)] = None
    focus_distance_mm: Length
    pixel_filter: choice("box", "gaussian") = "box"


class Target(SpecModel):
    textures: Annotated[List[text(non_empty=True)], AfterValidator(_textures_check), What("list of strings")]
    size_mm: Optional[number(gt=0, le=MAX_SIZE_MM)] = None
    texel_mm: Optional[TexelMM] = None
    slant_deg: vector(number(gt=-80, lt=80, joint=True), 2, "[about_x, about_y] of numbers") = [0.0, 0.0]
    illumination: choice("emissive", "diffuse") = "emissive"
    radiance: number(gt=0, le=MAX_RADIANCE) = 1.0
    tiling: Optional[choice(*TILINGS)] = None  # None: each texture's default (default_tiling)
    offset_mm: vector(number(ge=-MAX_SIZE_MM, le=MAX_SIZE_MM, joint=True), 2, "[dx, dy] of numbers") = [0.0, 0.0]


class Trajectory(SpecModel):
    start_mm: Length
    stop_mm: Length
    step_mm: Length
    speed_mm_s: Optional[number(gt=0, le=MAX_SPEED_MM_S)] = None
    dt_s: Optional[number(gt=0, le=MAX_DT_S)] = None
    accel_mm_s2: number(ge=-MAX_ACCEL_MM_S2, le=MAX_ACCEL_MM_S2) = 0.0


def _spp_check(v):
    """``render.spp``: an integer in [1, MAX_SPP] (the integer's own messages) or ``"auto"``."""
    if isinstance(v, str):
        if v != "auto":
            raise ValueError("must be a positive integer or 'auto'")
        return v
    return _bounds_check(ge=1, le=MAX_SPP)(v)


#: Defaults of the convergence control (``render.spp = "auto"``), resolved by :class:`Render`'s
#: properties; the spec itself stores None for a key not given, so that an integer spec's ``.data``
#: and digest are those it had before the keys existed.
#: ``spp_round`` is 16 = 4 x 4, a count the multijitter sampler keeps (a square grid) and a power of two:
#: Mitsuba's Kensler permutation (``permute_kensler``) cycle-walks within the next power of two for any
#: other count, a loop whose vector lanes wait for the slowest, and ``benchmarks/bench_spp.py`` measured
#: 6.7 M samples/s at 32 spp (multijitter makes it 35) against 11.3-12.8 at 16, 64 and 256 (one run, 128 px).
#: ``spp_stop_factor`` None: a frame that does not reach the target renders to ``spp_max``.
AUTO_SPP_DEFAULTS = {"target_iqm_bias": 0.01, "spp_max": 4096, "spp_round": 16, "spp_stop_factor": None}


class Render(SpecModel):
    """``[render]``. ``spp`` is the total sample count per pixel (the two halves together with
    ``split_halves``), or ``"auto"``: convergence-controlled rendering (Mitsuba, ``split_halves``;
    see :mod:`vtcsuite.render.convergence`) in rounds of two independent ``spp_round``-sample images
    until the estimated relative bias of the debiased IQM is below ``target_iqm_bias`` or the next
    round would pass ``spp_max`` samples per pixel in all (the frame is then flagged unconverged). With
    ``spp_stop_factor`` a frame also stops, flagged, from its second check on, once the budget fit
    projects more than ``spp_stop_factor x spp_max`` samples to reach the target (the bias falls as
    spp^-p with the fitted p). The rule is only as good as the estimate: at paper scale the estimator
    overstated the remaining bias of the photographs' far, noise-dominated frames about tenfold, so the
    rule stopped frames that more samples would have improved (README, the full profile)."""

    #: Whether this render table accepts ``spp = "auto"`` (a kind whose renderer has no round loop
    #: sets it False).
    SPP_AUTO: ClassVar[bool] = True

    renderer: choice("mitsuba", "reference") = "mitsuba"
    variant: choice(*MITSUBA_VARIANTS) = "auto"
    spp: Annotated[Union[StrictInt, StrictStr], AfterValidator(_spp_check), What("positive integer or 'auto'"),
                   Field(json_schema_extra={"minimum": 1, "maximum": MAX_SPP})] = 64
    sampler: choice(*MITSUBA_SAMPLERS) = "multijitter"
    seed: integer(ge=0, lt=2**31, joint=True) = 0
    split_halves: Annotated[StrictBool, What("boolean")] = True
    target_iqm_bias: Optional[number(gt=0, lt=1, joint=True)] = None
    spp_max: Optional[integer(ge=4, le=MAX_SPP)] = None
    spp_round: Optional[integer(ge=1, le=MAX_SPP)] = None
    spp_stop_factor: Optional[number(gt=1, le=1e9, joint=True)] = None

    @model_validator(mode="after")
    def _auto_checks(self):
        auto_keys = [k for k in AUTO_SPP_DEFAULTS if getattr(self, k) is not None]
        if self.spp != "auto":
            if auto_keys:
                raise ValueError(f"render.{auto_keys[0]} = {getattr(self, auto_keys[0])!r} applies to "
                                 f"render.spp = 'auto' only; render.spp = {self.spp!r}")
            return self
        if not self.SPP_AUTO:
            raise ValueError("render.spp = 'auto' is not available for this spec kind (its renderer has no "
                             "convergence control); give an integer render.spp")
        if self.renderer != "mitsuba":
            raise ValueError(f"render.spp = 'auto' controls Monte Carlo convergence; render.renderer = "
                             f"{self.renderer!r} must be 'mitsuba'")
        if not self.split_halves:
            raise ValueError("render.spp = 'auto' estimates the remaining bias from independent half images; "
                             "render.split_halves = false must be true")
        if self.spp_max_resolved < 4 * self.spp_round_resolved:
            raise ValueError(f"render.spp_max = {self.spp_max_resolved!r} is below two rounds of two "
                             f"render.spp_round = {self.spp_round_resolved!r} images "
                             f"({4 * self.spp_round_resolved} spp), the least the estimator needs")
        return self

    @property
    def target_iqm_bias_resolved(self) -> float:
        """``target_iqm_bias`` or its default (relative, dimensionless)."""
        v = self.target_iqm_bias
        return float(AUTO_SPP_DEFAULTS["target_iqm_bias"] if v is None else v)

    @property
    def spp_max_resolved(self) -> int:
        """``spp_max`` or its default: the ceiling of the total samples per pixel."""
        return int(AUTO_SPP_DEFAULTS["spp_max"] if self.spp_max is None else self.spp_max)

    @property
    def spp_round_resolved(self) -> int:
        """``spp_round`` or its default: samples per pixel of each half image of one round."""
        return int(AUTO_SPP_DEFAULTS["spp_round"] if self.spp_round is None else self.spp_round)


class IQM(SpecModel):
    Lc: integer(ge=0, le=1000) = 5
    Lr: integer(ge=0, le=1000) = 4
    window_fraction: number(gt=0, le=1, joint=True) = 0.9


def frame_count(start_mm: float, stop_mm: float, step_mm: float) -> int:
    """Number of distances from start to stop in steps (the same rule as :attr:`Spec.distances_mm`)."""
    return int(math.floor(abs(float(start_mm) - float(stop_mm)) / float(step_mm) + 1e-9)) + 1


def exactly_one_of(table, name: str, keys, what: str) -> str:
    """The one of ``keys`` that the spec table ``table`` (called ``name`` in messages) gives (not None).

    A spec's cross-check calls it where two keys say the same thing two ways (``fov_x_deg`` or
    ``focal_length_mm``); none or both is a ``ValueError`` naming every key, which the parser turns
    into a :class:`SpecError`: ``give exactly one of camera.fov_x_deg, camera.focal_length_mm (field
    of view); got none``.
    """
    given = [k for k in keys if getattr(table, k) is not None]
    if len(given) != 1:
        raise ValueError(f"give exactly one of {', '.join(f'{name}.{k}' for k in keys)} ({what}); "
                         f"got {', '.join(given) or 'none'}")
    return given[0]


def check_lens_choices(cam, name: str = "camera") -> None:
    """The lens keys of a camera table: the field of view as ``fov_x_deg`` or ``focal_length_mm`` (which
    needs ``sensor_width_mm``), the aperture as ``aperture_radius_mm`` or ``f_number`` (which needs
    ``focal_length_mm``); a ``ValueError`` naming the keys otherwise."""
    if exactly_one_of(cam, name, ("fov_x_deg", "focal_length_mm"), "field of view") == "focal_length_mm":
        if cam.sensor_width_mm is None:
            raise ValueError(f"{name}.focal_length_mm needs {name}.sensor_width_mm to give the field of view")
    if exactly_one_of(cam, name, ("aperture_radius_mm", "f_number"), "aperture") == "f_number":
        if cam.focal_length_mm is None:
            raise ValueError(f"{name}.f_number = {cam.f_number!r} needs {name}.focal_length_mm")


class CameraProperties:
    """What a ``[camera]`` table implies, shared by the spec kinds that have one (defocus, scene): frame
    size, field of view, focal length in px, aperture radius and the camera constant of Eq. A4."""

    @property
    def width_px(self) -> int:
        return int(self.camera.resolution_px[0])

    @property
    def height_px(self) -> int:
        return int(self.camera.resolution_px[1])

    @property
    def fov_x_deg(self) -> float:
        c = self.camera
        if c.fov_x_deg is not None:
            return float(c.fov_x_deg)
        return math.degrees(2 * math.atan(0.5 * c.sensor_width_mm / c.focal_length_mm))

    @property
    def focal_length_px(self) -> float:
        """``f_px = (width / 2) / tan(fov_x / 2)``."""
        return focal_length_px(self.width_px, self.fov_x_deg)

    @property
    def aperture_radius_mm(self) -> float:
        c = self.camera
        if c.aperture_radius_mm is not None:
            return float(c.aperture_radius_mm)
        return float(c.focal_length_mm) / (2.0 * float(c.f_number))

    @property
    def camera_k_px_mm(self) -> float:
        """Thin-lens camera constant of Eq. A4 in px*mm: ``k = a * f_px``."""
        return self.aperture_radius_mm * self.focal_length_px


class Spec(CameraProperties, SpecBase):
    """A validated defocus spec (tables ``camera``, ``target``, ``trajectory``, ``render``, ``iqm``).

    Attribute access to every table (``spec.render.spp``); derived quantities (focal length in
    pixels, aperture radius, the frame list) are properties computed from the fields; nothing is
    stored twice. Build one with :func:`parse_spec` or :func:`load_spec`.
    """

    name: text(non_empty=True)
    description: text() = ""
    camera: Camera
    target: Target
    trajectory: Trajectory
    render: Render = Field(default_factory=Render)
    iqm: IQM = Field(default_factory=IQM)
    _size_mm: Optional[float] = PrivateAttr(None)
    _kinematics: Optional[tuple] = PrivateAttr(None)

    @model_validator(mode="after")
    def _cross_checks(self):
        cam, traj, tg = self.camera, self.trajectory, self.target
        check_lens_choices(cam)
        exactly_one_of(traj, "trajectory", ("speed_mm_s", "dt_s"), "time base")
        R0 = cam.focus_distance_mm
        for key in ("start_mm", "stop_mm"):
            if getattr(traj, key) <= R0:
                raise ValueError(f"trajectory.{key} = {getattr(traj, key)!r} must be > camera.focus_distance_mm = "
                                 f"{R0!r} (the cues are defined for R > R0)")
        path = abs(traj.start_mm - traj.stop_mm)
        if traj.start_mm == traj.stop_mm:
            raise ValueError(f"trajectory.start_mm and trajectory.stop_mm are both {traj.start_mm!r}")
        if traj.step_mm > path:
            raise ValueError(f"trajectory.step_mm = {traj.step_mm!r} is longer than the path ({path!r} mm)")
        n = frame_count(traj.start_mm, traj.stop_mm, traj.step_mm)
        if n * len(tg.textures) > MAX_FRAMES:
            raise ValueError(f"trajectory.step_mm = {traj.step_mm!r} gives {n} distances x {len(tg.textures)} "
                             f"textures = {n * len(tg.textures)} frames; at most {MAX_FRAMES} per dataset")
        v0 = traj.speed_mm_s if traj.speed_mm_s is not None else traj.step_mm / traj.dt_s
        a = traj.accel_mm_s2
        if a < 0 and v0 * v0 + 2 * a * path <= 0:
            raise ValueError(f"trajectory.accel_mm_s2 = {a!r} stops the plane before it reaches stop_mm "
                             f"(needs v0^2 + 2 a s > 0 with v0 = {v0!r} mm/s, s = {path!r} mm)")
        if self.render.renderer == "reference":
            if cam.pixel_filter != "box":
                raise ValueError(f"render.renderer = 'reference' integrates over square pixels; "
                                 f"camera.pixel_filter = {cam.pixel_filter!r} must be 'box'")
            if any(tg.slant_deg):
                raise ValueError(f"render.renderer = 'reference' is for fronto-parallel planes; "
                                 f"target.slant_deg = {list(tg.slant_deg)!r} must be [0, 0]")
        # The IQM window and offsets must fit in the frame.
        w, h = cam.resolution_px
        q = self.iqm
        ww, wh = round(q.window_fraction * w), round(q.window_fraction * h)
        need_w, need_h = ww + 2 * q.Lc, wh + 2 * q.Lr
        if need_w > w or need_h > h or ww < 1 or wh < 1:
            def smallest(n0, L):
                """The smallest side n >= n0 with round(f n) + 2 L <= n and round(f n) >= 1, or None."""
                f = q.window_fraction
                if L > 0 and f >= 1:
                    return None
                n = max(n0, 1)
                while n <= MAX_SIDE_PX and (round(f * n) + 2 * L > n or round(f * n) < 1):
                    n += 1
                return n if n <= MAX_SIDE_PX else None

            sw, sh = smallest(w, q.Lc), smallest(h, q.Lr)
            f_max = min((w - 2 * q.Lc) / w, (h - 2 * q.Lr) / h)
            hints = ([f"at least [{sw}, {sh}] px"] if sw and sh else []) + \
                    ([f"iqm.window_fraction <= {f_max:.3f}"] if f_max > 0 else ["smaller offsets"])
            raise ValueError(
                f"camera.resolution_px = {list(cam.resolution_px)!r} is too small for the IQM window: "
                f"iqm.window_fraction = {q.window_fraction!r} with Lc = {q.Lc}, Lr = {q.Lr} needs "
                f"{need_w}x{need_h} px; use {' or '.join(hints)}")
        if min(w, h) < 4 * max(q.Lc, q.Lr, 1):
            raise ValueError(f"camera.resolution_px = {list(cam.resolution_px)!r} is too small for the IQM offsets "
                             f"(Lc = {q.Lc}, Lr = {q.Lr}): need at least {4 * max(q.Lc, q.Lr, 1)} px per side")
        check_texture_keys(tg.textures, "target.textures")
        self._check_physics()
        return self

    def _check_physics(self):
        """What the numbers imply, checked before anything renders: a blur disc no larger than the frame,
        a plane that covers the view plus blur, and frame times a float32 header can hold."""
        R_all = self.distances_mm
        far = max(R_all, key=lambda R: abs(self.blur_radius_px(R)))
        blur = float(self.blur_radius_px(far))
        limit = max(self.width_px, self.height_px)
        if not blur <= limit:
            raise ValueError(
                f"the blur radius reaches {blur:.4g} px at R = {far:g} mm (aperture {self.aperture_radius_mm:g} mm, "
                f"f_px = {self.focal_length_px:.4g}, camera.focus_distance_mm = {self.camera.focus_distance_mm!r}, "
                f"camera.fov_x_deg = {self.fov_x_deg:.4g}); at most the frame size, {limit} px: the frame would be a "
                "uniform blur")
        if self.target.size_mm is not None and not any(self.target.slant_deg):
            for R in R_all:
                need = 2 * (0.5 * max(self.width_px, self.height_px) + abs(float(self.blur_radius_px(R))) + 1) \
                    * R / self.focal_length_px
                if self.target.size_mm < need:
                    raise ValueError(f"target.size_mm = {self.target.size_mm!r} does not cover the view plus blur at "
                                     f"R = {R:g} mm (needs at least {need:.4g} mm); leave it out for the default")
        t_end = self.kinematics()[-1][0]
        if not (math.isfinite(t_end) and t_end <= MAX_TIME_S):
            which = "trajectory.speed_mm_s" if self.trajectory.speed_mm_s is not None else "trajectory.dt_s"
            raise ValueError(f"{which} = {getattr(self.trajectory, which.split('.')[1])!r} makes the path last "
                             f"{t_end:.4g} s; at most {MAX_TIME_S:g} s")

    def texture_names(self) -> list:
        return list(self.target.textures)

    # -- camera (the rest in CameraProperties) ------------------------------------------------
    @property
    def focus_distance_mm(self) -> float:
        return float(self.camera.focus_distance_mm)

    def blur_radius_px(self, R_mm):
        return abs(blur_radius(R_mm, self.focus_distance_mm, self.camera_k_px_mm))

    # -- target / trajectory -----------------------------------------------------------------
    @property
    def textures(self) -> list:
        return list(self.target.textures)

    @property
    def distances_mm(self) -> list:
        return [k[1] for k in self._frame_kinematics()]

    def _distances(self) -> list:
        t = self.trajectory
        start, stop, step = float(t.start_mm), float(t.stop_mm), float(t.step_mm)
        n = frame_count(start, stop, step)
        sign = -1.0 if stop < start else 1.0
        return [round(start + sign * i * step, 9) for i in range(n)]

    def kinematics(self):
        """Per frame ``(time_s, range_mm, range_rate_mm_s, range_accel_mm_s2)``, exact.

        Motion along the path with initial speed ``v0`` and constant change of speed ``a``
        (``accel_mm_s2``): the path length ``s = v0 t + a t^2 / 2``, so the time at which the
        plane reaches each distance solves that quadratic. ``R_dot = sign * (v0 + a t)``,
        ``R_ddot = sign * a``, with ``sign = -1`` when approaching (stop < start).
        """
        return list(self._frame_kinematics())

    def _frame_kinematics(self) -> tuple:
        """:meth:`kinematics`, computed once (a frozen spec; every frame asks for it, and computing it per
        frame made a job quadratic in its frames: 1.1 ms a frame at 300 frames)."""
        if self._kinematics is not None:
            return self._kinematics
        t = self.trajectory
        start = float(t.start_mm)
        R = self._distances()
        sign = -1.0 if float(t.stop_mm) < start else 1.0
        v0 = float(t.speed_mm_s) if t.speed_mm_s is not None else float(t.step_mm) / float(t.dt_s)
        a = float(t.accel_mm_s2)
        out = []
        for r in R:
            s = abs(r - start)
            if a == 0.0:
                ts = s / v0
            else:
                disc = v0 * v0 + 2 * a * s
                ts = (-v0 + math.sqrt(disc)) / a
            out.append((ts, r, sign * (v0 + a * ts), sign * a))
        self._kinematics = tuple(out)
        return self._kinematics

    @property
    def size_mm(self) -> float:
        v = self.target.size_mm
        if v is not None:
            return float(v)
        if self._size_mm is None:  # computed once: a frozen spec's every frame asks for it
            # Cover the view and the blur margin at every distance, with 10 % to spare.
            half = max((0.5 * max(self.width_px, self.height_px) + float(self.blur_radius_px(R)) + 2.0) * R
                       / self.focal_length_px for R in self.distances_mm)
            self._size_mm = 2.2 * half / math.cos(math.radians(max(map(abs, self.target.slant_deg))))
        return self._size_mm

    @property
    def texel(self) -> dict:
        return texel_size_mm(min(self.distances_mm), self.focal_length_px, requested_mm=self.target.texel_mm)

    # -- texture placement ----------------------------------------------------------------------
    def texture_tiling(self, name: str) -> str:
        """The tiling of texture ``name``: ``target.tiling``, or the texture's default."""
        return self.target.tiling if self.target.tiling is not None else default_tiling(name)

    @property
    def offset_mm(self) -> tuple:
        """``(dx, dy)`` of ``target.offset_mm`` as floats."""
        return float(self.target.offset_mm[0]), float(self.target.offset_mm[1])

    def view_half_extent_mm(self, R_mm: float) -> tuple:
        """Half-width and half-height (mm) of the plane a fronto-parallel frame at ``R_mm`` reads:
        the view plus the blur margin of the reference renderer (``ceil(sigma + 0.5) + 1`` px)."""
        pad = math.ceil(float(self.blur_radius_px(R_mm)) + 0.5) + 1
        mm_per_px = R_mm / self.focal_length_px
        c = math.cos(math.radians(max(map(abs, self.target.slant_deg))))
        return (0.5 * self.width_px + pad) * mm_per_px / c, (0.5 * self.height_px + pad) * mm_per_px / c

    @with_texture_files
    def texture_records(self) -> Dict[str, dict]:
        """The manifest's ``textures``: :meth:`texture_record` per texture of ``target.textures``."""
        return {t: self.texture_record(t) for t in self.textures}

    @with_texture_files
    def texture_record(self, name: str) -> dict:
        """The manifest's entry for texture ``name``: :func:`texture_info` (family, ``sha256``,
        measured ``beta``, ``size_texels``) plus ``size_mm`` (texels x ``texel_mm``), ``tiling`` and
        ``offset_mm`` as this spec lays it."""
        info = texture_info(name)
        texel = float(self.texel["texel_mm"])
        w, h = info["size_texels"]
        return {**info, "size_mm": [w * texel, h * texel], "tiling": self.texture_tiling(name),
                "offset_mm": list(self.offset_mm)}

    @with_texture_files
    def texture_frame_attributes(self, name: str) -> dict:
        """The frame-header attributes about texture ``name`` (``texture_sha256``, ``texture_beta``,
        ``texture_tiling``, ``texture_offset_x_mm``, ``texture_offset_y_mm``)."""
        info = texture_info(name)
        dx, dy = self.offset_mm
        return {"texture_sha256": info["sha256"], "texture_beta": float(info["beta"]),
                "texture_tiling": self.texture_tiling(name), "texture_offset_x_mm": dx, "texture_offset_y_mm": dy}

    @with_texture_files
    def check_coverage(self):
        """With ``target.tiling = "none"``, refuse (:class:`SpecError` naming the file, the key, the
        texture and both sizes) a source image that does not cover the view plus blur around
        ``target.offset_mm`` at every distance (the widest is at the farthest one)."""
        if self.target.tiling != "none":
            return self
        texel = float(self.texel["texel_mm"])
        dx, dy = self.offset_mm
        R = max(self.distances_mm)
        hx, hy = self.view_half_extent_mm(R)
        for t in self.textures:
            w, h = texture_size_texels(t)
            w_mm, h_mm = w * texel, h * texel
            if abs(dx) + hx > 0.5 * w_mm or abs(dy) + hy > 0.5 * h_mm:
                at = f" shifted by target.offset_mm = [{dx:g}, {dy:g}]" if (dx or dy) else ""
                raise SpecError(
                    f"{self.source}: target.tiling = 'none': texture {t!r} is {w_mm:.1f} x {h_mm:.1f} mm "
                    f"({w} x {h} texels of target texel {texel:.4g} mm), which does not cover the view plus blur at "
                    f"the farthest distance R = {R:g} mm ({2 * hx:.1f} x {2 * hy:.1f} mm{at}); use tiling "
                    "'mirror' or 'repeat', a smaller offset or a larger texel_mm")
        return self

    @with_texture_files
    def check_textures(self):
        """As :meth:`SpecBase.check_textures`, then :meth:`check_coverage`."""
        super().check_textures()
        return self.check_coverage()

    def frame_ids(self):
        """Every (texture, frame index) pair of the dataset, in render order."""
        n = len(self.distances_mm)
        return [(tex, i) for tex in self.textures for i in range(n)]

    # -- overrides ---------------------------------------------------------------------------------
    def with_overrides(self, overrides: Optional[Mapping] = None, /, **kw) -> "Spec":
        """A new validated spec with ``overrides`` (dotted keys: ``{"render.spp": 64}``) applied.

        Convenience keywords, translated onto dotted keys (None is ignored): ``resolution`` (width;
        the height keeps the aspect ratio), ``spp``, ``textures``, ``step_mm``, ``renderer``,
        ``seed``, ``sampler``, ``variant``, ``radiance``, ``aperture_radius_mm`` (drops
        ``camera.f_number``), ``tiling``, ``offset_mm``. File textures are checked (opened and decoded)
        again, and their coverage with ``tiling = "none"``.
        """
        dotted = {_dotted(k): v for k, v in (overrides or {}).items()}
        mapping = {"spp": "render.spp", "renderer": "render.renderer", "seed": "render.seed",
                   "sampler": "render.sampler", "variant": "render.variant", "textures": "target.textures",
                   "step_mm": "trajectory.step_mm", "radiance": "target.radiance",
                   "aperture_radius_mm": "camera.aperture_radius_mm", "tiling": "target.tiling",
                   "offset_mm": "target.offset_mm"}
        for key, val in kw.items():
            if val is None:
                continue
            if key == "resolution":
                w, h = self.camera.resolution_px
                if isinstance(val, bool) or not isinstance(val, int):
                    raise SpecError(f"{self.source}: override resolution must be an integer width in px, got {val!r}")
                dotted["camera.resolution_px"] = [val, max(1, int(round(val * h / w)))]
            elif key in mapping:
                dotted[mapping[key]] = val
            else:
                raise SpecError(f"{self.source}: unknown override {key!r} (known: resolution, "
                                f"{', '.join(mapping)}, or dotted keys table.key)")
        if "camera.aperture_radius_mm" in dotted and "camera.f_number" not in dotted and self.camera.f_number is not None:
            dotted["camera.f_number"] = None  # the radius replaces the f-number
        return apply_overrides(self, dotted, parse_spec).check_textures()


#: ``[render]`` keys that have a meaning only with ``spp = "auto"``.
AUTO_ONLY_KEYS = ("target_iqm_bias", "spp_max", "spp_round", "spp_stop_factor")


def drop_auto_only(data: Mapping, overrides: Mapping) -> tuple:
    """``(overrides, dropped)``: when ``overrides`` (dotted keys) set ``render.spp`` to a number on a spec
    (``data``) whose ``spp = "auto"``, the auto-only keys the spec sets lose their meaning; they are added to
    the overrides as removed (None) and named in ``dropped``, rather than left to fail validation."""
    over = dict(overrides)
    ren = (data.get("render") or {}) if isinstance(data, Mapping) else {}
    if "render.spp" not in over or over["render.spp"] == "auto" or ren.get("spp") != "auto":
        return over, []
    dropped = [f"render.{k}" for k in AUTO_ONLY_KEYS if ren.get(k) is not None and f"render.{k}" not in over]
    for k in dropped:
        over[k] = None
    return over, dropped


def parse_spec(raw: Dict[str, Any], *, source: str = "<dict>") -> Spec:
    """Validate a spec given as a dict (e.g. parsed TOML); no file is opened (see :func:`load_spec`)."""
    if isinstance(raw, Mapping) and raw.get("kind") is not None:
        raise wrong_spec_kind(source, kind_of_spec_data(raw, source))  # an unknown kind: the error lists the known ones
    if isinstance(raw, Mapping) and "target" not in raw and ("background" in raw or "occluders" in raw):
        raise SpecError(f"{source}: has [background]/[[occluders]] but no kind: a scene spec needs kind = 'scene'")
    spec = parse_model(Spec, drop_nones(raw), source)
    spec._origin = spec._label = source
    return spec


def drop_nones(raw):
    """Top-level and table entries set to None mean "not given" (as an override removing a key)."""
    if not isinstance(raw, Mapping):
        return raw
    return {k: ({kk: vv for kk, vv in v.items() if vv is not None} if isinstance(v, Mapping) else v)
            for k, v in raw.items() if v is not None}


def builtin_spec_path(name: str) -> Path:
    return SCENES_DIR / f"{name}.toml"


def read_toml(path_or_name):
    """``(raw dict, path)`` of a TOML spec given by path or built-in name.

    A built-in spec's path is given as ``scenes/NAME.toml`` (its place in the repository), the same in
    every checkout. ``FileNotFoundError`` naming it when there is no such file or built-in spec; :class:`SpecError`
    naming the path for a folder, a device or other non-regular file (``/dev/null``), an unreadable
    file, a binary (non-UTF-8) file and invalid TOML (with the parser's line and column).
    """
    path = Path(path_or_name)
    label = None
    if not path.exists() and builtin_spec_path(str(path_or_name)).is_file():
        path = builtin_spec_path(str(path_or_name))
        # a built-in spec is named as the repository names it, wherever the checkout is (datasets record
        # their spec's source: an absolute path would differ between two clones)
        label = Path(SCENES_DIR.name) / path.name
    if not path.exists():
        raise FileNotFoundError(f"spec file {str(path_or_name)!r} does not exist (nor is it a built-in spec name: "
                                f"{', '.join(sorted(p.stem for p in SCENES_DIR.glob('*.toml')))})")
    if path.is_dir():
        raise SpecError(f"spec {str(path)!r} is a folder, not a TOML file")
    if not path.is_file():
        raise SpecError(f"spec {str(path)!r} is not a regular file (a device, pipe or socket); give a TOML file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SpecError(f"spec {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    if not data.strip():
        raise SpecError(f"spec {str(path)!r} is empty")
    if len(data) > MAX_SPEC_BYTES:
        raise SpecError(f"spec {str(path)!r} is {len(data)} bytes; the limit is {MAX_SPEC_BYTES} bytes (a spec is a few kB)")
    for bom, enc in ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"), (b"\xff\xfe", "UTF-16"),
                     (b"\xfe\xff", "UTF-16")):
        if data.startswith(bom):
            raise SpecError(f"spec {str(path)!r} is {enc} text (byte-order mark {bom.hex()}); save it as UTF-8")
    data = data.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark (some editors write one) is harmless
    try:
        text_ = data.decode("utf-8")
        if "\x00" in text_:
            raise UnicodeDecodeError("utf-8", data, text_.index("\x00"), text_.index("\x00") + 1, "NUL byte")
    except UnicodeDecodeError as exc:
        raise SpecError(f"spec {str(path)!r} is a binary file, not TOML text (byte {exc.start}: {exc.reason})") from None
    _check_toml_depth(path, text_)
    try:
        raw = tomllib.loads(text_)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise SpecError(f"{path}: arrays or inline tables nested deeper than the parser allows (a spec nests at most "
                        f"{MAX_SPEC_DEPTH} levels)") from None
    return resolve_texture_paths(raw, path, source=str(label or path)), (label or path)


#: Per spec kind (``kind`` key; None: defocus, "study": a study's grid), the keys that hold texture names:
#: ``(table, key, is_list, table_is_array)``.
TEXTURE_FIELDS = {
    None: [("target", "textures", True, False)],
    "scene": [("background", "texture", False, False), ("occluders", "texture", False, True)],
    "sequence": [("target", "texture", False, False)],
    "world": [("walls", "texture", False, True)],
    "stereo": [("ground", "texture", False, False), ("obstacles", "texture", False, True)],
    "study": [("grid", "textures", True, False)],
}


def looks_like_path(value: str) -> bool:
    """Whether a texture value is meant as a file path (a folder separator or an extension) rather than a
    library name: the rule :func:`check_texture_keys` uses too."""
    return "/" in value or os.sep in value or bool(Path(value).suffix)


def resolve_texture_paths(raw, spec_path, *, source: str | None = None):
    """``raw`` (a spec file's table) with every relative texture path made absolute against the folder of
    the spec file ``spec_path``: a spec means the same images from any working directory, and a dataset
    records where they were. Library names and absolute paths are left as written. A relative path that
    names no file there is a :class:`SpecError` naming the key, the path as written and where it looked.
    A spec given as a dict (no file) is not passed here: its relative paths keep resolving against the
    current folder."""
    if not isinstance(raw, Mapping):
        return raw
    kind = raw.get("kind")
    fields = TEXTURE_FIELDS.get(kind if isinstance(kind, str) else None, [])
    folder = Path(os.path.abspath(Path(spec_path).parent))
    label = source or str(spec_path)

    def fix(value, key):
        if not isinstance(value, str) or value in TEXTURES or not looks_like_path(value) or os.path.isabs(value):
            return value
        full = os.path.normpath(str(folder / value))
        if not os.path.isfile(full):
            raise SpecError(f"{label}: {key} = {value!r}: no such file: looked in {full!r} (a relative texture path "
                            f"resolves against the spec's folder, {str(folder)!r})")
        return full

    out = dict(raw)
    for table, key, is_list, is_array in fields:
        t = out.get(table)
        if is_array:
            if not isinstance(t, list):
                continue
            rows = []
            for i, row in enumerate(t):
                if isinstance(row, Mapping) and key in row:
                    row = {**row, key: fix(row[key], f"{table}[{i}].{key}")}
                rows.append(row)
            out[table] = rows
        elif isinstance(t, Mapping) and key in t:
            v = t[key]
            if is_list and isinstance(v, list):
                v = [fix(x, f"{table}.{key}[{i}]") for i, x in enumerate(v)]
            elif not is_list:
                v = fix(v, f"{table}.{key}")
            out[table] = {**t, key: v}
    return out


#: The largest spec file read (bytes), and the deepest key or value nesting accepted.
MAX_SPEC_BYTES = 1 << 20
MAX_SPEC_DEPTH = 32


def _check_toml_depth(path, text_: str) -> None:
    """Refuse a key of more than :data:`MAX_SPEC_DEPTH` dotted parts or brackets nested deeper, before
    parsing (Python's TOML parser takes time quadratic in a dotted key's depth: 20,000 parts, 8 s).
    A lexical scan that skips quoted strings and comments; conservative, never slower than linear."""
    stack: list[str] = []  # the open brackets
    dots = 0
    in_key = True  # in a key: from a line's (or an inline table entry's) start to its '=', or a [table] header
    quote = None
    i, n = 0, len(text_)
    line_no = 1
    while i < n:
        c = text_[i]
        if quote:
            if text_.startswith(quote, i):
                i += len(quote)
                quote = None
                continue
            if c == "\\" and quote in ('"', '"""'):
                i += 2
                continue
            if c == "\n":
                line_no += 1
            i += 1
            continue
        if c in "\"'":
            quote = c * 3 if text_.startswith(c * 3, i) else c
            i += len(quote)
            continue
        if c == "#":
            j = text_.find("\n", i)
            i = n if j < 0 else j
            continue
        if c == "\n":
            line_no += 1
            if not stack:
                dots, in_key = 0, True
        elif c == "=":
            dots, in_key = 0, False
        elif c == "." and in_key:
            dots += 1
            if dots >= MAX_SPEC_DEPTH:
                raise SpecError(f"{path}: line {line_no}: a key of more than {MAX_SPEC_DEPTH} dotted parts (a spec nests "
                                f"at most {MAX_SPEC_DEPTH} levels)")
        elif c in "[{":
            stack.append(c)
            if c == "{":
                dots, in_key = 0, True
            if len(stack) > MAX_SPEC_DEPTH:
                raise SpecError(f"{path}: line {line_no}: arrays or tables nested more than {MAX_SPEC_DEPTH} levels deep "
                                f"(a spec nests at most {MAX_SPEC_DEPTH} levels)")
        elif c == "," and stack and stack[-1] == "{":
            dots, in_key = 0, True
        elif c in "]}":
            if stack:
                stack.pop()
        i += 1


def load_spec(path_or_name) -> Spec:
    """Load and validate a TOML spec from a path, or a built-in one by name (``"paper"``); file
    textures are opened and decoded now, so that a bad one fails before anything is written."""
    raw, path = read_toml(path_or_name)
    return parse_spec(raw, source=str(path)).check_textures()

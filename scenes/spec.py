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
    environment), ``radiance`` (scale).
``[trajectory]``
    ``start_mm``, ``stop_mm``, ``step_mm`` (distances visited, start to stop); the time base:
    ``speed_mm_s`` (initial speed along the path) *or* ``dt_s`` (frame interval at the initial
    speed); optional ``accel_mm_s2`` (constant change of speed along the path, so that the TVTC is
    also tested with R_ddot != 0).
``[render]``
    ``renderer`` (``"mitsuba"`` or ``"reference"``), ``variant`` (``"auto"`` or a Mitsuba variant),
    ``spp``, ``sampler``, ``seed``, ``split_halves`` (Mitsuba: render each frame as two independent
    half-budget images, stored as channels ``Y_a`` and ``Y_b`` beside their mean ``Y``, so that the
    analysis can cancel the 1/spp Monte Carlo bias of the IQM).
``[iqm]``
    ``Lc``, ``Lr``, ``window_fraction``: the analysis window, checked against the resolution.

Unknown keys, wrong types and out-of-range values raise :class:`SpecError`, whose message names
the file, the key (``table.key``) and the value.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Tuple

import tomllib

from vtcsuite.errors import SpecError
from vtcsuite.imaging import blur_radius, focal_length_px

from .textures import texel_size_mm

__all__ = ["Spec", "SpecError", "load_spec", "parse_spec", "builtin_spec_path", "SCENES_DIR"]

SCENES_DIR = Path(__file__).resolve().parent

MITSUBA_SAMPLERS = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")
MITSUBA_VARIANTS = ("auto", "scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb")


def _num(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _int(x):
    return isinstance(x, int) and not isinstance(x, bool)


# key -> (type check, type name, range check or None, range description, default)
_Field = Tuple[Callable[[Any], bool], str, Callable[[Any], bool] | None, str, Any]
REQUIRED = object()

SCHEMA: Dict[str, Dict[str, _Field]] = {
    "": {
        "name": (lambda v: isinstance(v, str), "string", lambda v: v.strip() != "", "non-empty", REQUIRED),
        "description": (lambda v: isinstance(v, str), "string", None, "", ""),
    },
    "camera": {
        "resolution_px": (lambda v: isinstance(v, list) and len(v) == 2 and all(_int(i) for i in v),
                          "[width, height] of integers", lambda v: min(v) >= 1, "both >= 1", REQUIRED),
        "fov_x_deg": (_num, "number", lambda v: 0 < v < 180, "in (0, 180)", None),
        "focal_length_mm": (_num, "number", lambda v: v > 0, "> 0", None),
        "sensor_width_mm": (_num, "number", lambda v: v > 0, "> 0", None),
        "aperture_radius_mm": (_num, "number", lambda v: v > 0, "> 0", None),
        "f_number": (_num, "number", lambda v: v > 0, "> 0", None),
        "focus_distance_mm": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "pixel_filter": (lambda v: isinstance(v, str), "string", lambda v: v in ("box", "gaussian"),
                         "one of box, gaussian", "box"),
    },
    "target": {
        "textures": (lambda v: isinstance(v, list) and all(isinstance(i, str) for i in v), "list of strings",
                     lambda v: len(v) >= 1 and len(set(v)) == len(v), "non-empty, no duplicates", REQUIRED),
        "size_mm": (_num, "number", lambda v: v > 0, "> 0", None),
        "texel_mm": (_num, "number", lambda v: v > 0, "> 0", None),
        "slant_deg": (lambda v: isinstance(v, list) and len(v) == 2 and all(_num(i) for i in v),
                      "[about_x, about_y] of numbers", lambda v: all(abs(i) < 80 for i in v), "each in (-80, 80)",
                      [0.0, 0.0]),
        "illumination": (lambda v: isinstance(v, str), "string", lambda v: v in ("emissive", "diffuse"),
                         "one of emissive, diffuse", "emissive"),
        "radiance": (_num, "number", lambda v: v > 0, "> 0", 1.0),
    },
    "trajectory": {
        "start_mm": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "stop_mm": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "step_mm": (_num, "number", lambda v: v > 0, "> 0", REQUIRED),
        "speed_mm_s": (_num, "number", lambda v: v > 0, "> 0", None),
        "dt_s": (_num, "number", lambda v: v > 0, "> 0", None),
        "accel_mm_s2": (_num, "number", None, "", 0.0),
    },
    "render": {
        "renderer": (lambda v: isinstance(v, str), "string", lambda v: v in ("mitsuba", "reference"),
                     "one of mitsuba, reference", "mitsuba"),
        "variant": (lambda v: isinstance(v, str), "string", lambda v: v in MITSUBA_VARIANTS,
                    "one of " + ", ".join(MITSUBA_VARIANTS), "auto"),
        "spp": (_int, "integer", lambda v: v >= 1, ">= 1", 64),
        "sampler": (lambda v: isinstance(v, str), "string", lambda v: v in MITSUBA_SAMPLERS,
                    "one of " + ", ".join(MITSUBA_SAMPLERS), "multijitter"),
        "seed": (_int, "integer", lambda v: 0 <= v < 2**31, "in [0, 2^31)", 0),
        "split_halves": (lambda v: isinstance(v, bool), "boolean", None, "", True),
    },
    "iqm": {
        "Lc": (_int, "integer", lambda v: v >= 0, ">= 0", 5),
        "Lr": (_int, "integer", lambda v: v >= 0, ">= 0", 4),
        "window_fraction": (_num, "number", lambda v: 0 < v <= 1, "in (0, 1]", 0.9),
    },
}


@dataclass(frozen=True)
class Spec:
    """A validated spec. ``data`` holds every table with defaults filled in (plain dicts/lists).

    Derived quantities (focal length in pixels, aperture radius, the frame list) are properties
    computed from ``data``; nothing is stored twice.
    """

    data: Dict[str, Any]
    source: str = "<dict>"

    # -- camera ---------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def width_px(self) -> int:
        return int(self.data["camera"]["resolution_px"][0])

    @property
    def height_px(self) -> int:
        return int(self.data["camera"]["resolution_px"][1])

    @property
    def fov_x_deg(self) -> float:
        c = self.data["camera"]
        if c.get("fov_x_deg") is not None:
            return float(c["fov_x_deg"])
        return math.degrees(2 * math.atan(0.5 * c["sensor_width_mm"] / c["focal_length_mm"]))

    @property
    def focal_length_px(self) -> float:
        """``f_px = (width / 2) / tan(fov_x / 2)``."""
        return focal_length_px(self.width_px, self.fov_x_deg)

    @property
    def aperture_radius_mm(self) -> float:
        c = self.data["camera"]
        if c.get("aperture_radius_mm") is not None:
            return float(c["aperture_radius_mm"])
        return float(c["focal_length_mm"]) / (2.0 * float(c["f_number"]))

    @property
    def focus_distance_mm(self) -> float:
        return float(self.data["camera"]["focus_distance_mm"])

    @property
    def camera_k_px_mm(self) -> float:
        """Thin-lens camera constant of Eq. A4 in px*mm: ``k = a * f_px``."""
        return self.aperture_radius_mm * self.focal_length_px

    def blur_radius_px(self, R_mm):
        return abs(blur_radius(R_mm, self.focus_distance_mm, self.camera_k_px_mm))

    # -- target / trajectory -----------------------------------------------------------------
    @property
    def textures(self) -> list:
        return list(self.data["target"]["textures"])

    @property
    def distances_mm(self) -> list:
        t = self.data["trajectory"]
        start, stop, step = float(t["start_mm"]), float(t["stop_mm"]), float(t["step_mm"])
        n = int(math.floor(abs(start - stop) / step + 1e-9)) + 1
        sign = -1.0 if stop < start else 1.0
        return [round(start + sign * i * step, 9) for i in range(n)]

    def kinematics(self):
        """Per frame ``(time_s, range_mm, range_rate_mm_s, range_accel_mm_s2)``, exact.

        Motion along the path with initial speed ``v0`` and constant change of speed ``a``
        (``accel_mm_s2``): the path length ``s = v0 t + a t^2 / 2``, so the time at which the
        plane reaches each distance solves that quadratic. ``R_dot = sign * (v0 + a t)``,
        ``R_ddot = sign * a``, with ``sign = -1`` when approaching (stop < start).
        """
        t = self.data["trajectory"]
        start = float(t["start_mm"])
        R = self.distances_mm
        sign = -1.0 if float(t["stop_mm"]) < start else 1.0
        v0 = float(t["speed_mm_s"]) if t.get("speed_mm_s") is not None else float(t["step_mm"]) / float(t["dt_s"])
        a = float(t.get("accel_mm_s2", 0.0))
        out = []
        for r in R:
            s = abs(r - start)
            if a == 0.0:
                ts = s / v0
            else:
                disc = v0 * v0 + 2 * a * s
                ts = (-v0 + math.sqrt(disc)) / a
            out.append((ts, r, sign * (v0 + a * ts), sign * a))
        return out

    @property
    def size_mm(self) -> float:
        v = self.data["target"].get("size_mm")
        if v is not None:
            return float(v)
        # Cover the view and the blur margin at every distance, with 10 % to spare.
        half = max((0.5 * max(self.width_px, self.height_px) + float(self.blur_radius_px(R)) + 2.0) * R
                   / self.focal_length_px for R in self.distances_mm)
        return 2.2 * half / math.cos(math.radians(max(map(abs, self.data["target"]["slant_deg"]))))

    @property
    def texel(self) -> dict:
        return texel_size_mm(min(self.distances_mm), self.focal_length_px,
                             requested_mm=self.data["target"].get("texel_mm"))

    # -- identity --------------------------------------------------------------------------------
    def to_json(self) -> str:
        return json.dumps(self.data, sort_keys=True, separators=(",", ":"))

    @property
    def digest(self) -> str:
        """SHA-256 of the canonical JSON of the full spec (defaults included)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def frame_ids(self):
        """Every (texture, frame index) pair of the dataset, in render order."""
        return [(tex, i) for tex in self.textures for i in range(len(self.distances_mm))]

    def with_overrides(self, **kw) -> "Spec":
        """A new validated spec with overrides: ``resolution``, ``spp``, ``textures``, ``step_mm``,
        ``renderer``, ``seed``, ``sampler``, ``variant``, ``aperture_radius_mm``; None is ignored."""
        d = copy.deepcopy(self.data)
        mapping = {
            "spp": ("render", "spp"), "renderer": ("render", "renderer"), "seed": ("render", "seed"),
            "sampler": ("render", "sampler"), "variant": ("render", "variant"),
            "textures": ("target", "textures"), "step_mm": ("trajectory", "step_mm"),
            "radiance": ("target", "radiance"),
        }
        for key, val in kw.items():
            if val is None:
                continue
            if key == "resolution":
                w, h = d["camera"]["resolution_px"]
                d["camera"]["resolution_px"] = [int(val), max(1, int(round(int(val) * h / w)))]
            elif key == "aperture_radius_mm":
                d["camera"]["aperture_radius_mm"] = val
                d["camera"].pop("f_number", None)
            elif key in mapping:
                table, k = mapping[key]
                d[table][k] = val
            else:
                raise SpecError(f"{self.source}: unknown override {key!r}")
        return parse_spec(d, source=f"{self.source} (with overrides)")


def _validate(raw: Dict[str, Any], source: str, schema=None, cross=None) -> Dict[str, Any]:
    """Check ``raw`` against ``schema`` (default: the defocus :data:`SCHEMA`), fill defaults, then
    run the cross-field checks ``cross`` (default: :func:`_cross_checks`)."""
    schema = SCHEMA if schema is None else schema
    cross = _cross_checks if cross is None else cross
    if not isinstance(raw, dict):
        raise SpecError(f"{source}: a spec must be a table, got {type(raw).__name__}")
    out: Dict[str, Any] = {}
    for key in raw:
        if key not in schema[""] and key not in schema:
            known = sorted(set(schema[""]) | (set(schema) - {""}))
            raise SpecError(f"{source}: unknown key {key!r} = {raw[key]!r} (known at the top level: {', '.join(known)})")
    for table, fields in schema.items():
        if table == "":
            section, prefix = raw, ""
        else:
            section = raw.get(table, {})
            prefix = f"{table}."
            if not isinstance(section, dict):
                raise SpecError(f"{source}: {table} must be a table, got {section!r}")
            for key in section:
                if key not in fields:
                    raise SpecError(f"{source}: unknown key {prefix}{key} = {section[key]!r} "
                                    f"(known in [{table}]: {', '.join(fields)})")
        values = {}
        for key, (is_type, type_name, in_range, range_desc, default) in fields.items():
            if key not in section:
                if default is REQUIRED:
                    raise SpecError(f"{source}: missing required key {prefix}{key}")
                if default is not None:
                    values[key] = copy.deepcopy(default)
                continue
            v = section[key]
            if not is_type(v):
                raise SpecError(f"{source}: {prefix}{key} must be a {type_name}, got {v!r}")
            if in_range is not None and not in_range(v):
                raise SpecError(f"{source}: {prefix}{key} must be {range_desc}, got {v!r}")
            values[key] = copy.deepcopy(v)
        if table == "":
            out.update(values)
        else:
            out[table] = values
    cross(out, source)
    return out


def _cross_checks(d: Dict[str, Any], source: str):
    cam, traj = d["camera"], d["trajectory"]

    def one_of(table, keys, what):
        given = [k for k in keys if d[table].get(k) is not None]
        if len(given) != 1:
            raise SpecError(f"{source}: give exactly one of {', '.join(f'{table}.{k}' for k in keys)} ({what}); "
                            f"got {', '.join(given) or 'none'}")
        return given[0]

    if one_of("camera", ("fov_x_deg", "focal_length_mm"), "field of view") == "focal_length_mm":
        if cam.get("sensor_width_mm") is None:
            raise SpecError(f"{source}: camera.focal_length_mm needs camera.sensor_width_mm to give the field of view")
    if one_of("camera", ("aperture_radius_mm", "f_number"), "aperture") == "f_number":
        if cam.get("focal_length_mm") is None:
            raise SpecError(f"{source}: camera.f_number = {cam['f_number']!r} needs camera.focal_length_mm")
    one_of("trajectory", ("speed_mm_s", "dt_s"), "time base")
    R0 = cam["focus_distance_mm"]
    for key in ("start_mm", "stop_mm"):
        if traj[key] <= R0:
            raise SpecError(f"{source}: trajectory.{key} = {traj[key]!r} must be > camera.focus_distance_mm = {R0!r} "
                            "(the cues are defined for R > R0)")
    if traj["start_mm"] == traj["stop_mm"]:
        raise SpecError(f"{source}: trajectory.start_mm and trajectory.stop_mm are both {traj['start_mm']!r}")
    if traj["step_mm"] > abs(traj["start_mm"] - traj["stop_mm"]):
        raise SpecError(f"{source}: trajectory.step_mm = {traj['step_mm']!r} is longer than the path "
                        f"({abs(traj['start_mm'] - traj['stop_mm'])!r} mm)")
    v0 = traj["speed_mm_s"] if traj.get("speed_mm_s") is not None else traj["step_mm"] / traj["dt_s"]
    a = traj.get("accel_mm_s2", 0.0)
    path = abs(traj["start_mm"] - traj["stop_mm"])
    if a < 0 and v0 * v0 + 2 * a * path <= 0:
        raise SpecError(f"{source}: trajectory.accel_mm_s2 = {a!r} stops the plane before it reaches stop_mm "
                        f"(needs v0^2 + 2 a s > 0 with v0 = {v0!r} mm/s, s = {path!r} mm)")
    if d["render"]["renderer"] == "reference":
        if cam["pixel_filter"] != "box":
            raise SpecError(f"{source}: render.renderer = 'reference' integrates over square pixels; "
                            f"camera.pixel_filter = {cam['pixel_filter']!r} must be 'box'")
        if any(d["target"]["slant_deg"]):
            raise SpecError(f"{source}: render.renderer = 'reference' is for fronto-parallel planes; "
                            f"target.slant_deg = {d['target']['slant_deg']!r} must be [0, 0]")
    # The IQM window and offsets must fit in the frame.
    w, h = cam["resolution_px"]
    q = d["iqm"]
    ww, wh = round(q["window_fraction"] * w), round(q["window_fraction"] * h)
    need_w, need_h = ww + 2 * q["Lc"], wh + 2 * q["Lr"]
    if need_w > w or need_h > h or ww < 1 or wh < 1:
        raise SpecError(
            f"{source}: camera.resolution_px = {cam['resolution_px']!r} is too small for the IQM window: "
            f"iqm.window_fraction = {q['window_fraction']!r} with Lc = {q['Lc']}, Lr = {q['Lr']} needs "
            f"{need_w}x{need_h} px"
        )
    if min(w, h) < 4 * max(q["Lc"], q["Lr"], 1):
        raise SpecError(f"{source}: camera.resolution_px = {cam['resolution_px']!r} is too small for the IQM offsets "
                        f"(Lc = {q['Lc']}, Lr = {q['Lr']}): need at least {4 * max(q['Lc'], q['Lr'], 1)} px per side")


def parse_spec(raw: Dict[str, Any], *, source: str = "<dict>") -> Spec:
    """Validate a spec given as a dict (e.g. parsed TOML)."""
    return Spec(_validate(copy.deepcopy(raw), source), source)


def builtin_spec_path(name: str) -> Path:
    return SCENES_DIR / f"{name}.toml"


def read_toml(path_or_name):
    """``(raw dict, path)`` of a TOML spec given by path or built-in name."""
    path = Path(path_or_name)
    if not path.is_file() and builtin_spec_path(str(path_or_name)).is_file():
        path = builtin_spec_path(str(path_or_name))
    if not path.is_file():
        raise FileNotFoundError(f"spec file {str(path_or_name)!r} does not exist")
    try:
        return tomllib.loads(path.read_text()), path
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None


def load_spec(path_or_name) -> Spec:
    """Load and validate a TOML spec from a path, or a built-in one by name (``"paper"``)."""
    raw, path = read_toml(path_or_name)
    if raw.get("kind") == "sequence":
        raise SpecError(f"{path}: a sequence spec (kind = 'sequence'); use `vtcsuite ttc`")
    return parse_spec(raw, source=str(path))

"""The acceptance sweep: every bad input a careful user might give, tried from a shell.

Each entry of :data:`CASES` is one bad input: a spec key with a bad value (nan, inf, -inf,
1e300, 1e-300, 0, negative, wrong type, empty list, unknown key), a bad spec file, a bad option
value, a bad output path or a dataset that is not what the command needs. Each is run as a user
runs it, ``python -m vtcsuite ...`` in a subprocess (tiny sizes, the reference renderer), and must
give the promised answer (README, "What a dataset promises"):

* exit 2 (exit 3 for ``verify`` of a damaged dataset), never a traceback or an internal error;
* the last line of stderr is ``vtcsuite COMMAND: error: ...`` (no usage block above it, nothing
  else but progress, warning and note lines: no decoder advice) and it names the input: the file,
  the key or option, and the value;
* every dataset that existed before is byte-identical afterwards, and a new output folder is not
  created (or, for a late failure, holds no partial output).

The whole sweep in subprocesses takes minutes on 2 cores: it is marked ``slow``. The same table
runs in-process through :func:`vtcsuite.cli.main` (unmarked, seconds), and a representative quick
subset (``quick=True``) runs in subprocesses unmarked. The operating-system errors that need a
fault (a full disk, a permission refused to root) are simulated in-process by monkeypatching;
a read-only folder is made with ``chattr +i`` where the file system supports it (root ignores
permission bits). ``python tests/test_bad_input.py`` prints the sweep as a table with the counts.
"""

from __future__ import annotations

import copy
import errno
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

# -- the base spec every spec case edits: 48 px, 5 frames, one texture, reference renderer ---------
BASE = {
    "name": "bad",
    "camera": {"resolution_px": [48, 48], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["checker"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 300.0, "step_mm": 150.0, "speed_mm_s": 10.0},
    "render": {"renderer": "reference"},
    "iqm": {"window_fraction": 0.5},
}
#: A tiny sequence spec (the ``ttc`` cases edit it).
SEQ = {
    "name": "seq", "kind": "sequence",
    "camera": {"resolution_px": [64, 48], "fx_px": 75.0, "fy_px": 75.0},
    "target": {"texture": "pebbles", "texel_mm": 0.5},
    "motion": {"start_distance_mm": 1000.0, "frames": 6, "dt_s": 0.05, "velocity_mm_s": [0.0, 0.0, -200.0]},
    "render": {"renderer": "reference", "supersample": 1},
    "analysis": {"levels": 2},
}
#: A tiny scene spec (the ``scene`` cases edit it): 48 px, 3 frames of a fronto-parallel
#: background approached, reference renderer (every channel, noise-free, rendered in this process).
SCENE = {
    "name": "sbad", "kind": "scene",
    "camera": {"resolution_px": [48, 48], "fov_x_deg": 30.0, "aperture_radius_mm": 4.0, "focus_distance_mm": 200.0},
    "background": {"texture": "checker", "distance_mm": 600.0},
    "motion": {"frames": 3, "step_mm": 50.0, "speed_mm_s": 50.0},
    "render": {"renderer": "reference"},
    "iqm": {"Lc": 3, "Lr": 2, "grid": [2, 2]},
}
#: An occluder in front of SCENE's background (its cases also set ``render.renderer = 'mitsuba'``: the
#: reference renders one fronto-parallel plane only). Every such case is refused before anything renders.
OCCLUDER = {"texture": "pebbles", "distance_mm": 300.0, "size_mm": [40.0, 60.0], "centre_mm": [-12.0, 0.0]}
DELETE = object()  # an override value: remove the key


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _array_of_tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(d: dict) -> str:
    """TOML text of a spec dict (top-level scalars first, then the tables and arrays of tables, a list of
    dicts as ``[[name]]``; nan/inf as TOML writes them)."""
    lines = [f"{k} = {toml_value(v)}" for k, v in d.items() if not isinstance(v, dict) and not _array_of_tables(v)]
    for table, body in d.items():
        if isinstance(body, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in body.items()]
        elif _array_of_tables(body):
            for item in body:
                lines.append(f"[[{table}]]")
                lines += [f"{k} = {toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def edited(base: dict, overrides: dict) -> dict:
    """``base`` with dotted-key ``overrides`` (``DELETE`` removes a key; a top-level key may be set to a
    non-table value, e.g. ``camera = 1``)."""
    d = copy.deepcopy(base)
    for key, v in overrides.items():
        *tables, name = key.split(".")
        node = d
        for t in tables:
            node = node.setdefault(t, {})
        if v is DELETE:
            node.pop(name, None)
        else:
            node[name] = v
    return d


# -- the cases -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One bad input. ``argv`` and ``names`` may hold ``{spec}`` (the spec file written from
    ``spec``/``seq`` overrides), ``{out}`` (a new output path that must not appear), ``{ds}`` (a copy of an
    analysed dataset, which must not change), ``{seqds}``, ``{other_frames}``, ``{other_textures}``,
    ``{tmp}`` and files made by ``setup`` (see :func:`prepare`)."""

    id: str
    argv: tuple
    names: tuple
    rc: int = 2
    spec: dict | None = None  # dotted-key overrides of BASE written to {spec}
    seq: dict | None = None  # dotted-key overrides of SEQ written to {spec}
    scene: dict | None = None  # dotted-key overrides of SCENE written to {spec}
    setup: str | None = None  # a key of SETUPS
    quick: bool = False
    changes_ds: bool = False  # the case damages {ds} on purpose (the damage itself is the input)
    fresh_out: bool = True  # {out} must not exist afterwards
    known: str | None = None  # an open bug, described: the case is a strict xfail until it is fixed


RENDER = ("render", "{spec}", "--out", "{out}", "--quiet")
NAN, INF = float("nan"), float("inf")


def spec_case(key, value, *, names=None, quick=False, extra=None, id=None, known=None):
    """``render`` of BASE with ``key = value``: exit 2, the message names the file, the key and the value."""
    over = {key: value, **(extra or {})}
    shown = key.split(".")[-1] if value is DELETE else key
    if names is None:
        names = ("{spec}", shown) + (() if value is DELETE or isinstance(value, (list, dict)) else (_shown(value),))
    label = id or f"spec:{key}={'<deleted>' if value is DELETE else toml_value(value) if not isinstance(value, dict) else 'table'}"
    return Case(label, RENDER, tuple(names), spec=over, quick=quick, known=known)


def _shown(v) -> str:
    """How a value appears in a message (Python's repr, as the spec errors write it)."""
    return repr(v)


def seq_case(key, value, *, names=None, quick=False, id=None):
    names = names or ("{spec}", key) + (() if isinstance(value, list) else (_shown(value),))
    label = id or f"seq:{key}={toml_value(value)}"
    return Case(label, ("ttc", "{spec}", "--out", "{out}"), tuple(names), seq={key: value}, quick=quick)


NUMERIC_BAD = (NAN, INF, -INF, 1e300, "abc", True, [])

#: Open bugs found by this sweep (strict xfails through ``known=`` until they are fixed): none left; the
#: four it found (an unbounded blur radius, size_mm checked only by the renderer, frame times overflowing
#: float32 headers, a constant texture image) are fixed in the spec and texture layers.


def _numeric(key, *extra_values, skip=(), quick_value=None):
    out = []
    for v in (*NUMERIC_BAD, *extra_values):
        if any(v is s or v == s for s in skip if not (isinstance(v, float) and math.isnan(v))):
            continue
        out.append(spec_case(key, v, quick=(quick_value is not None and toml_value(v) == toml_value(quick_value))))
    return out


SPEC_CASES = [
    # camera
    spec_case("camera.resolution_px", [0, 48]), spec_case("camera.resolution_px", [-48, 48]),
    spec_case("camera.resolution_px", [48.5, 48]), spec_case("camera.resolution_px", [48]),
    spec_case("camera.resolution_px", []), spec_case("camera.resolution_px", "48"),
    spec_case("camera.resolution_px", [200000, 200000], quick=True), spec_case("camera.resolution_px", [NAN, 48]),
    spec_case("camera.resolution_px", [16, 16], names=("{spec}", "camera.resolution_px", "[16, 16]")),
    *_numeric("camera.fov_x_deg", 0.0, -30.0, 180.0, quick_value=NAN),
    spec_case("camera.fov_x_deg", 1e-300),
    *_numeric("camera.aperture_radius_mm", 0.0, -8.0),
    *_numeric("camera.focus_distance_mm", 0.0, -200.0),
    spec_case("camera.focus_distance_mm", 1e-300, extra={"trajectory.start_mm": 900.0}),
    spec_case("camera.pixel_filter", "gauss"), spec_case("camera.pixel_filter", 1),
    spec_case("camera.pixel_filter", "gaussian", names=("{spec}", "camera.pixel_filter", "'gaussian'")),
    spec_case("camera.f_number", 2.0, names=("{spec}", "camera.aperture_radius_mm", "camera.f_number")),
    spec_case("camera.focal_length_mm", 25.0, names=("{spec}", "camera.fov_x_deg", "camera.focal_length_mm")),
    spec_case("camera.focal_length_mm", NAN, extra={"camera.fov_x_deg": DELETE, "camera.sensor_width_mm": 36.0}),
    spec_case("camera.sensor_width_mm", INF, extra={"camera.fov_x_deg": DELETE, "camera.focal_length_mm": 25.0}),
    spec_case("camera.zoom", 3, names=("{spec}", "camera.zoom", "3")),
    spec_case("camera.focus_distance_mm", DELETE, names=("{spec}", "camera.focus_distance_mm")),
    spec_case("camera", 1, names=("{spec}", "camera", "1"), id="spec:camera=1 (not a table)"),
    # target
    spec_case("target.textures", [], names=("{spec}", "target.textures")),
    spec_case("target.textures", "checker"), spec_case("target.textures", [1]),
    spec_case("target.textures", [""]), spec_case("target.textures", ["checker", "checker"]),
    spec_case("target.textures", ["no_such_texture"], names=("{spec}", "no_such_texture")),
    *_numeric("target.size_mm", 0.0, -1.0),
    spec_case("target.size_mm", 1.0),
    *_numeric("target.texel_mm", 0.0, -0.2, 1e-300),
    spec_case("target.slant_deg", [NAN, 0.0]), spec_case("target.slant_deg", [90.0, 0.0]),
    spec_case("target.slant_deg", [0.0]), spec_case("target.slant_deg", "abc"),
    spec_case("target.slant_deg", [10.0, 0.0], names=("{spec}", "target.slant_deg", "[10.0, 0.0]")),
    spec_case("target.illumination", "glow"), spec_case("target.illumination", 1),
    *_numeric("target.radiance", 0.0, -1.0),
    # trajectory
    *_numeric("trajectory.start_mm", 0.0, -900.0, 100.0, quick_value=INF),
    *_numeric("trajectory.stop_mm", 0.0, -300.0, 200.0),
    *_numeric("trajectory.step_mm", 0.0, -150.0, 1e-300, 1e-6),
    *_numeric("trajectory.speed_mm_s", 0.0, -10.0),
    spec_case("trajectory.speed_mm_s", 1e-300),
    spec_case("trajectory.dt_s", 1.0, names=("{spec}", "trajectory.speed_mm_s", "trajectory.dt_s")),
    spec_case("trajectory.dt_s", NAN, extra={"trajectory.speed_mm_s": DELETE}),
    *_numeric("trajectory.accel_mm_s2", -1000.0),
    # render
    spec_case("render.renderer", "blender"), spec_case("render.renderer", 1),
    spec_case("render.variant", "cuda_x"), spec_case("render.spp", 0), spec_case("render.spp", -1),
    spec_case("render.spp", 1.5), spec_case("render.spp", NAN), spec_case("render.spp", "64"),
    spec_case("render.spp", 10**12), spec_case("render.sampler", "sobol"), spec_case("render.seed", -1),
    spec_case("render.seed", 2**31), spec_case("render.seed", 1.5), spec_case("render.split_halves", 1),
    spec_case("render.split_halves", "yes"),
    # iqm
    spec_case("iqm.Lc", -1), spec_case("iqm.Lc", 1.5), spec_case("iqm.Lc", NAN), spec_case("iqm.Lc", 1001),
    spec_case("iqm.Lc", 30, names=("{spec}", "iqm.window_fraction", "Lc = 30")),
    spec_case("iqm.Lr", -4), spec_case("iqm.Lr", "4"),
    *_numeric("iqm.window_fraction", 0.0, -0.5, 1.5, 1e-300),
    # top level
    spec_case("foo", 1, names=("{spec}", "foo")), spec_case("name", DELETE, names=("{spec}", "name")),
    spec_case("name", ""), spec_case("name", 1), spec_case("extra.x", 1, names=("{spec}", "extra")),
    spec_case("kind", "weird"),
]

SEQ_CASES = [
    seq_case("motion.frames", 2), seq_case("motion.frames", 10**9), seq_case("motion.dt_s", NAN),
    seq_case("motion.dt_s", 0.0), seq_case("motion.velocity_mm_s", [NAN, 0.0, 0.0]),
    seq_case("motion.velocity_mm_s", [0.0, 0.0]), seq_case("motion.start_distance_mm", INF),
    seq_case("motion.step_pattern", []), seq_case("target.texel_mm", INF), seq_case("target.texel_mm", 1e-300),
    seq_case("target.texture", "no_such_texture", names=("{spec}", "no_such_texture")),
    seq_case("camera.resolution_px", [16, 16]), seq_case("camera.fx_px", -75.0),
    seq_case("camera.resolution_px", [100000, 100000]), seq_case("analysis.levels", 0),
    seq_case("analysis.levels", 100), seq_case("render.supersample", 0), seq_case("camera.zoom", 2),
]

SPEC_FILE_CASES = [
    Case("file:missing", ("render", "{tmp}/nope.toml", "--out", "{out}"), ("{tmp}/nope.toml", "does not exist")),
    Case("file:directory", ("render", "{tmp}", "--out", "{out}"), ("{tmp}", "folder")),
    Case("file:/dev/null", ("render", "/dev/null", "--out", "{out}"), ("/dev/null", "not a regular file")),
    Case("file:binary", ("render", "{tmp}/bin.toml", "--out", "{out}"), ("{tmp}/bin.toml", "binary"),
         setup="files", quick=True),
    Case("file:empty", ("render", "{tmp}/empty.toml", "--out", "{out}"), ("{tmp}/empty.toml", "empty"),
         setup="files"),
    Case("file:invalid TOML", ("render", "{tmp}/invalid.toml", "--out", "{out}"), ("{tmp}/invalid.toml", "TOML"),
         setup="files"),
    Case("file:a PNG given as spec", ("render", "{tmp}/grey.png", "--out", "{out}"), ("{tmp}/grey.png",),
         setup="files"),
    Case("file:sequence spec to render", ("render", "ttc_nasa", "--out", "{out}"), ("ttc_nasa.toml", "ttc")),
    Case("file:defocus spec to ttc", ("ttc", "paper", "--out", "{out}"), ("paper.toml",)),
    Case("file:missing spec to ttc", ("ttc", "{tmp}/nope.toml", "--out", "{out}"), ("{tmp}/nope.toml",)),
]

OPTION_CASES = [
    Case("opt:--seed abc", RENDER + ("--seed", "abc"), ("--seed", "'abc'"), spec={}, quick=True),
    Case("opt:--seed -1", RENDER + ("--seed", "-1"), ("--seed", "'-1'"), spec={}),
    Case("opt:--seed 2^40", RENDER + ("--seed", str(2**40)), ("render.seed", str(2**40)), spec={}),
    Case("opt:--spp 0", RENDER + ("--spp", "0"), ("--spp", "'0'"), spec={}),
    Case("opt:--spp 1.5", RENDER + ("--spp", "1.5"), ("--spp", "'1.5'"), spec={}),
    Case("opt:--spp 10^12", RENDER + ("--spp", str(10**12)), ("render.spp", str(10**12)), spec={}),
    Case("opt:--step-mm 1e-6", RENDER + ("--step-mm", "1e-6"), ("trajectory.step_mm", "1e-06"), spec={},
         quick=True),
    Case("opt:--step-mm 0", RENDER + ("--step-mm", "0"), ("--step-mm", "'0'"), spec={}),
    Case("opt:--step-mm nan", RENDER + ("--step-mm", "nan"), ("--step-mm", "'nan'"), spec={}),
    Case("opt:--step-mm inf", RENDER + ("--step-mm", "inf"), ("--step-mm", "'inf'"), spec={}),
    Case("opt:--step-mm 1e999", RENDER + ("--step-mm", "1e999"), ("--step-mm", "'1e999'"), spec={}),
    Case("opt:--step-mm 5000 (longer than the path)", RENDER + ("--step-mm", "5000"), ("trajectory.step_mm", "5000"),
         spec={}),
    Case("opt:--resolution 100000", RENDER + ("--resolution", "100000"), ("camera.resolution_px", "100000"),
         spec={}),
    Case("opt:--resolution 0", RENDER + ("--resolution", "0"), ("--resolution", "'0'"), spec={}),
    Case("opt:--resolution 8", RENDER + ("--resolution", "8"), ("camera.resolution_px", "[8, 8]"), spec={}),
    Case("opt:--resolution 1e3", RENDER + ("--resolution", "1e3"), ("--resolution", "'1e3'"), spec={}),
    Case("opt:--renderer blender", RENDER + ("--renderer", "blender"), ("--renderer", "'blender'"), spec={}),
    Case("opt:--textures missing file", RENDER + ("--textures", "{tmp}/missing.png"), ("{tmp}/missing.png",),
         spec={}),
    Case("opt:--textures a text file", RENDER + ("--textures", "{tmp}/notes.png"), ("{tmp}/notes.png",), spec={},
         setup="files", quick=True),
    Case("opt:--textures a 4x4 image", RENDER + ("--textures", "{tmp}/tiny.png"), ("{tmp}/tiny.png", "8x8"),
         spec={}, setup="files"),
    Case("opt:--textures a truncated PNG", RENDER + ("--textures", "{tmp}/truncated.png"), ("{tmp}/truncated.png",),
         spec={}, setup="files"),
    Case("opt:--textures a folder", RENDER + ("--textures", "{tmp}"), ("{tmp}",), spec={}),
    Case("opt:--textures /dev/null", RENDER + ("--textures", "/dev/null"), ("/dev/null",), spec={}),
    Case("opt:--textures one file twice", RENDER + ("--textures", "{tmp}/grey.png,{tmp}/./grey.png"),
         ("target.textures", "{tmp}/grey.png", "{tmp}/./grey.png"), spec={}, setup="files"),
    Case("opt:--textures checker,checker", RENDER + ("--textures", "checker,checker"), ("target.textures",),
         spec={}),
    Case("opt:--textures ,", RENDER + ("--textures", ","), ("--textures", "names no texture"), spec={}),
    Case("opt:--textures unknown name", RENDER + ("--textures", "grasss"), ("grasss",), spec={}),
    Case("opt:unknown option", RENDER + ("--sppp", "4"), ("--sppp",), spec={}),
    Case("opt:unknown command", ("rendr", "paper"), ("rendr",)),
    Case("opt:ttc --levels 0", ("ttc", "{seqds}", "--out", "{out}", "--levels", "0"), ("--levels", "'0'"),
         quick=True),
    Case("opt:ttc --levels -1", ("ttc", "{seqds}", "--out", "{out}", "--levels", "-1"), ("--levels", "'-1'")),
    Case("opt:ttc --levels 100", ("ttc", "{seqds}", "--out", "{out}", "--levels", "100"), ("--levels", "'100'")),
    Case("opt:ttc --levels abc", ("ttc", "{seqds}", "--out", "{out}", "--levels", "abc"), ("--levels", "'abc'")),
    Case("opt:analyze --method bogus", ("analyze", "{ds}", "--method", "bogus"), ("--method", "'bogus'")),
    Case("opt:analyze --alt-method bogus", ("analyze", "{ds}", "--alt-method", "bogus"), ("--alt-method", "'bogus'")),
    Case("opt:analyze --iqm-source x", ("analyze", "{ds}", "--iqm-source", "x"), ("--iqm-source", "'x'")),
    Case("opt:render without --out", ("render", "paper"), ("--out",)),
]

OUTPUT_CASES = [
    Case("out:render --out below a file", ("render", "{spec}", "--out", "{tmp}/afile/ds", "--quiet"),
         ("--out", "{tmp}/afile/ds", "{tmp}/afile"), spec={}, setup="files", quick=True),
    Case("out:render --out a file", ("render", "{spec}", "--out", "{tmp}/afile", "--quiet"), ("--out", "{tmp}/afile"),
         spec={}, setup="files"),
    Case("out:render --out a read-only folder", ("render", "{spec}", "--out", "{tmp}/ro", "--quiet"),
         ("--out", "{tmp}/ro"), spec={}, setup="readonly"),
    Case("out:render --out below a read-only folder", ("render", "{spec}", "--out", "{tmp}/ro/ds", "--quiet"),
         ("--out", "{tmp}/ro"), spec={}, setup="readonly"),
    Case("out:render --out a non-empty folder", ("render", "{spec}", "--out", "{tmp}/notes", "--quiet"),
         ("{tmp}/notes", "holds files the suite did not write", "thesis.tex"), spec={}, setup="files"),
    Case("out:render --out a dataset of another spec", ("render", "{spec}", "--out", "{ds}", "--quiet"),
         ("{ds}", "different spec"), spec={"camera.aperture_radius_mm": 3.0}),
    Case("out:report --out a file", ("report", "{ds}", "--out", "{tmp}/afile"), ("--out", "{tmp}/afile"),
         setup="files"),
    Case("out:report --out below a file", ("report", "{ds}", "--out", "{tmp}/afile/rep"), ("--out", "{tmp}/afile"),
         setup="files"),
    Case("out:report --out a read-only folder", ("report", "{ds}", "--out", "{tmp}/ro"), ("--out", "{tmp}/ro"),
         setup="readonly"),
    Case("out:reproduce --out a file", ("reproduce", "--out", "{tmp}/afile"), ("--out", "{tmp}/afile"),
         setup="files"),
    Case("out:reproduce --report a file", ("reproduce", "--out", "{out}", "--report", "{tmp}/afile"),
         ("--report", "{tmp}/afile"), setup="files"),
    Case("out:theory --out a file", ("theory", "--out", "{tmp}/afile"), ("--out", "{tmp}/afile"), setup="files"),
    Case("out:theory --out a read-only folder", ("theory", "--out", "{tmp}/ro"), ("--out", "{tmp}/ro"),
         setup="readonly"),
    Case("out:validate-renderer --out a file", ("validate-renderer", "--out", "{tmp}/afile", "--quick"),
         ("--out", "{tmp}/afile"), setup="files"),
    Case("out:ttc-report --out a file", ("ttc-report", "--out", "{tmp}/afile", "--data", "{out}"),
         ("--out", "{tmp}/afile"), setup="files"),
    Case("out:ttc --out a file", ("ttc", "{spec}", "--out", "{tmp}/afile"), ("--out", "{tmp}/afile"), seq={},
         setup="files"),
    Case("out:ttc --out below a file", ("ttc", "{spec}", "--out", "{tmp}/afile/seq"), ("--out", "{tmp}/afile"),
         seq={}, setup="files"),
    Case("out:ttc of a dataset, --out a file", ("ttc", "{seqds}", "--out", "{tmp}/afile"), ("--out", "{tmp}/afile"),
         setup="files"),
    Case("out:analyze a read-only dataset", ("analyze", "{tmp}/ro_ds"), ("{tmp}/ro_ds",), setup="readonly_ds"),
]

DATASET_CASES = [
    Case("ds:analyze a missing folder", ("analyze", "{tmp}/nothere"), ("{tmp}/nothere",)),
    Case("ds:analyze a folder without manifest", ("analyze", "{tmp}"), ("{tmp}", "manifest")),
    Case("ds:verify a folder without manifest", ("verify", "{tmp}"), ("{tmp}", "manifest")),
    Case("ds:verify a file", ("verify", "{tmp}/afile"), ("{tmp}/afile",), setup="files"),
    Case("ds:report a folder without manifest", ("report", "{tmp}", "--out", "{out}"), ("{tmp}",)),
    Case("ds:ttc a folder without manifest", ("ttc", "{tmp}/empty_dir", "--out", "{out}"), ("{tmp}/empty_dir",),
         setup="files"),
    Case("ds:verify a manifest without spec", ("verify", "{ds}"), ("{ds}", "'spec'"), setup="no_spec",
         changes_ds=True, quick=True, rc=3),
    Case("ds:analyze a manifest without spec", ("analyze", "{ds}"), ("{ds}", "spec"), setup="no_spec",
         changes_ds=True),
    Case("ds:report a manifest without spec", ("report", "{ds}", "--out", "{out}"), ("{ds}", "spec"),
         setup="no_spec", changes_ds=True),
    Case("ds:verify a manifest that is not JSON", ("verify", "{ds}"), ("{ds}/manifest.json",), setup="bad_json",
         changes_ds=True, rc=3),
    Case("ds:analyze a manifest that is not JSON", ("analyze", "{ds}"), ("manifest.json",), setup="bad_json",
         changes_ds=True),
    Case("ds:analyze a manifest that is a JSON list", ("analyze", "{ds}"), ("manifest.json",), setup="json_list",
         changes_ds=True),
    Case("ds:verify a manifest that is empty", ("verify", "{ds}"), ("{ds}/manifest.json",), setup="empty_manifest",
         changes_ds=True, rc=3),
    Case("ds:analyze an edited manifest", ("analyze", "{ds}"), ("{ds}", "does not verify"), setup="edit_focus",
         changes_ds=True),
    Case("ds:verify an edited manifest", ("verify", "{ds}"), ("focus_distance_mm",), rc=3, setup="edit_focus",
         changes_ds=True),
    Case("ds:analyze a truncated frame", ("analyze", "{ds}"), ("{ds}", "does not verify"), setup="truncate_frame",
         changes_ds=True),
    Case("ds:ttc a defocus dataset", ("ttc", "{ds}", "--out", "{out}"),
         ("{ds}", "holds a defocus dataset, not a time-to-collision sequence dataset", "`vtcsuite report` reads it")),
    Case("ds:analyze a sequence dataset", ("analyze", "{seqds}"),
         ("{seqds}", "holds a time-to-collision sequence dataset, not a defocus dataset or a scene dataset",
          "`vtcsuite ttc DIR --out OUT` reads it")),
    Case("ds:report a sequence dataset", ("report", "{seqds}", "--out", "{out}"),
         ("{seqds}", "holds a time-to-collision sequence dataset, not a defocus dataset")),
    Case("ds:report a dataset not analysed", ("report", "{tmp}/unanalysed", "--out", "{out}"),
         ("{tmp}/unanalysed", "analy"), setup="unanalysed"),
    Case("ds:report --reference missing", ("report", "{ds}", "--out", "{out}", "--reference", "{tmp}/nothere"),
         ("{tmp}/nothere",)),
    Case("ds:report --reference with other frames", ("report", "{ds}", "--out", "{out}", "--reference",
                                                     "{other_frames}"), ("{other_frames}",), quick=True),
    Case("ds:report --reference with other textures", ("report", "{ds}", "--out", "{out}", "--reference",
                                                       "{other_textures}"), ("{other_textures}",)),
    Case("ds:report after the dataset changed since analyze", ("report", "{ds}", "--out", "{out}"),
         ("{ds}", "analy"), setup="rerendered", changes_ds=True, quick=True),
    Case("ds:ttc a damaged sequence", ("ttc", "{seqds}", "--out", "{out}"), ("{seqds}", "does not verify"),
         setup="damage_seq", changes_ds=True),
]


# -- scene specs and scene datasets -----------------------------------------------------------------------
SCENE_RENDER = ("render", "{spec}", "--out", "{out}", "--quiet")
MITSUBA = {"render.renderer": "mitsuba", "render.spp": 4}


def scene_case(key, value, *, names=None, extra=None, quick=False, id=None, known=None, argv=SCENE_RENDER):
    """``render`` of SCENE with ``key = value`` (and ``extra`` overrides): exit 2, the message names the file,
    the key and the value."""
    over = {key: value, **(extra or {})}
    shown = key.split(".")[-1] if value is DELETE else key
    if names is None:
        names = ("{spec}", shown) + (() if value is DELETE or isinstance(value, (list, dict)) else (_shown(value),))
    label = id or f"scene:{key}={'<deleted>' if value is DELETE else toml_value(value)}"
    return Case(label, argv, tuple(names), scene=over, quick=quick, known=known)


def occluder_case(label, names, **edit):
    """SCENE (Mitsuba) with one occluder, ``OCCLUDER`` edited (``DELETE`` removes a key)."""
    occ = {k: v for k, v in {**OCCLUDER, **edit}.items() if v is not DELETE}
    return Case(f"scene:occluders[0] {label}", SCENE_RENDER, ("{spec}", *names), scene={**MITSUBA, "occluders": [occ]})


def _scene_numeric(key, *extra_values, skip=(), quick_value=None):
    out = []
    for v in (*NUMERIC_BAD, *extra_values):
        if any(v is s or v == s for s in skip if not (isinstance(v, float) and math.isnan(v))):
            continue
        out.append(scene_case(key, v, quick=(quick_value is not None and toml_value(v) == toml_value(quick_value))))
    return out


STACK = {"camera.focus_distance_mm": DELETE}  # with camera.focus_distances_mm: a focal stack
SCENE_SPEC_CASES = [
    # camera
    scene_case("camera.resolution_px", [0, 48]), scene_case("camera.resolution_px", [100000, 100000]),
    scene_case("camera.resolution_px", "48"),
    *_scene_numeric("camera.fov_x_deg", 0.0, 180.0), *_scene_numeric("camera.aperture_radius_mm", 0.0, -4.0),
    *_scene_numeric("camera.focus_distance_mm", 0.0, -200.0),
    scene_case("camera.focus_distance_mm", DELETE, names=("{spec}", "camera.focus_distance_mm",
                                                          "camera.focus_distances_mm")),
    scene_case("camera.zoom", 2, names=("{spec}", "camera.zoom", "2")),
    scene_case("camera.pixel_filter", "gaussian", names=("{spec}", "camera.pixel_filter", "'gaussian'", "reference")),
    # focal stacks
    scene_case("camera.focus_distances_mm", [], extra=STACK, id="scene:focus list empty", quick=True),
    scene_case("camera.focus_distances_mm", [300.0, 200.0], extra=STACK, id="scene:focus list unsorted",
               names=("{spec}", "camera.focus_distances_mm", "increasing", "300.0", "200.0")),
    scene_case("camera.focus_distances_mm", [200.0, 250.0, 250.0], extra=STACK, id="scene:focus list duplicate",
               names=("{spec}", "camera.focus_distances_mm", "increasing", "250.0")),
    scene_case("camera.focus_distances_mm", [200.0, NAN], extra=STACK, names=("{spec}", "camera.focus_distances_mm[1]",
                                                                             "nan")),
    scene_case("camera.focus_distances_mm", [-200.0, 300.0], extra=STACK,
               names=("{spec}", "camera.focus_distances_mm[0]", "-200.0")),
    scene_case("camera.focus_distances_mm", "200", extra=STACK, names=("{spec}", "camera.focus_distances_mm", "'200'")),
    scene_case("camera.focus_distances_mm", [200.0 + i for i in range(1001)], extra=STACK,
               id="scene:focus list of 1001", names=("{spec}", "camera.focus_distances_mm", "1000")),
    scene_case("camera.focus_distances_mm", [200.0, 300.0], id="scene:focus_distance_mm and focus_distances_mm",
               names=("{spec}", "camera.focus_distance_mm", "camera.focus_distances_mm")),
    # background
    *_scene_numeric("background.distance_mm", 0.0, -600.0),
    scene_case("background.distance_mm", DELETE, names=("{spec}", "background.distance_mm")),
    scene_case("background.texture", DELETE, names=("{spec}", "background.texture")),
    scene_case("background.texture", "", names=("{spec}", "background.texture", "''")),
    scene_case("background.texture", 1), scene_case("background.texture", "grasss", names=("{spec}", "grasss")),
    scene_case("background.colour", "red", names=("{spec}", "background.colour", "'red'")),
    scene_case("background.slant_deg", [NAN, 0.0], names=("{spec}", "background.slant_deg[0]", "nan")),
    scene_case("background.slant_deg", [0.0, 80.0], names=("{spec}", "background.slant_deg[1]", "80.0")),
    scene_case("background.slant_deg", [1.0]),
    scene_case("background.slant_deg", [0.0, 10.0], id="scene:reference renderer with a slanted background",
               names=("{spec}", "render.renderer", "'reference'", "background.slant_deg", "[0.0, 10.0]")),
    scene_case("background.size_mm", [10.0, 10.0], id="scene:background too small",
               names=("{spec}", "background.size_mm", "[10.0, 10.0]", "does not cover")),
    scene_case("background.size_mm", [0.0, 10.0], names=("{spec}", "background.size_mm[0]", "0.0")),
    scene_case("background.size_mm", [INF, 10.0], names=("{spec}", "background.size_mm[0]", "inf")),
    scene_case("background.size_mm", []),
    *_scene_numeric("background.texel_mm", 0.0, -0.2),
    scene_case("background.tiling", "wrap"),
    scene_case("background.offset_mm", [NAN, 0.0], names=("{spec}", "background.offset_mm[0]", "nan")),
    scene_case("background.offset_mm", [1e300, 0.0], names=("{spec}", "background.offset_mm[0]", "1e+300")),
    scene_case("background", 1, names=("{spec}", "background", "1"), id="scene:background=1 (not a table)"),
    scene_case("background", DELETE, names=("{spec}", "background"), id="scene:no [background]"),
    scene_case("background.distance_mm", 6000.0, extra={"camera.aperture_radius_mm": 300.0},
               id="scene:blur larger than the frame", names=("{spec}", "blur radius", "48 px")),
    scene_case("motion.step_mm", 300.0, id="scene:the camera reaches the background",
               names=("{spec}", "background.distance_mm", "600.0", "600 mm")),
    # occluders (Mitsuba scenes; each refused before anything renders)
    scene_case("occluders", [OCCLUDER], id="scene:reference renderer with an occluder",
               names=("{spec}", "render.renderer", "'reference'", "occluder", "mitsuba")),
    occluder_case("behind the background", ("occluders[0].distance_mm", "700.0", "behind the background"),
                  distance_mm=700.0),
    occluder_case("at the background's depth", ("occluders[0].distance_mm", "600.0", "behind the background"),
                  distance_mm=600.0),
    occluder_case("reached by the camera", ("occluders[0].distance_mm", "100.5", "the camera reaches it"),
                  distance_mm=100.5),
    occluder_case("so near its blur exceeds the frame", ("blur radius", "48 px"), distance_mm=101.5),
    *[occluder_case(f"distance_mm={toml_value(v)}", ("occluders[0].distance_mm", _shown(v)), distance_mm=v)
      for v in (NAN, INF, 0.0, -1.0, "abc")],
    occluder_case("size_mm missing", ("occluders[0].size_mm",), size_mm=DELETE),
    occluder_case("size_mm=[0, 60]", ("occluders[0].size_mm[0]", "0.0"), size_mm=[0.0, 60.0]),
    occluder_case("size_mm=[40]", ("occluders[0].size_mm", "[40.0]"), size_mm=[40.0]),
    occluder_case("centre_mm=[nan, 0]", ("occluders[0].centre_mm[0]", "nan"), centre_mm=[NAN, 0.0]),
    occluder_case("texture missing", ("occluders[0].texture",), texture=DELETE),
    occluder_case("texture unknown", ("nosuch",), texture="nosuch"),
    occluder_case("unknown key", ("occluders[0].slant_deg", "[0.0, 1.0]"), slant_deg=[0.0, 1.0]),
    occluder_case("tiling=x", ("occluders[0].tiling", "'x'"), tiling="x"),
    occluder_case("texel_mm=0", ("occluders[0].texel_mm", "0.0"), texel_mm=0.0),
    Case("scene:occluders[1] bad, occluders[0] good", SCENE_RENDER, ("{spec}", "occluders[1].distance_mm", "nan"),
         scene={**MITSUBA, "occluders": [OCCLUDER, {**OCCLUDER, "distance_mm": NAN}]}),
    Case("scene:occluders=[1]", SCENE_RENDER, ("{spec}", "occluders[0]", "table", "1"),
         scene={**MITSUBA, "occluders": [1]}),
    Case("scene:occluders=1 (not an array of tables)", SCENE_RENDER, ("{spec}", "occluders", "[[occluders]]"),
         scene={**MITSUBA, "occluders": 1}),
    # motion
    *_scene_numeric("motion.step_mm", -50.0),
    scene_case("motion.step_mm", 0.0, names=("{spec}", "motion.step_mm", "0.0", "motion.frames")),
    scene_case("motion.frames", 0), scene_case("motion.frames", 10**9), scene_case("motion.frames", 1.5),
    *_scene_numeric("motion.speed_mm_s", 0.0, -50.0),
    scene_case("motion.dt_s", 1.0, names=("{spec}", "motion.speed_mm_s", "motion.dt_s")),
    scene_case("motion.speed_mm_s", DELETE, names=("{spec}", "motion.speed_mm_s", "motion.dt_s")),
    scene_case("motion.accel_mm_s2", -100.0, names=("{spec}", "motion.accel_mm_s2", "-100.0", "stops")),
    scene_case("motion.accel_mm_s2", NAN), scene_case("motion.accel_mm_s2", "abc"),
    scene_case("motion.velocity", 1, names=("{spec}", "motion.velocity")),
    # render
    scene_case("render.renderer", "cycles"), scene_case("render.spp", 0), scene_case("render.seed", -1),
    scene_case("render.aif_spp", 1), scene_case("render.aif_spp", 1.5), scene_case("render.variant", "cuda_x"),
    scene_case("render.sampler", "sobol"), scene_case("render.foo", 1, names=("{spec}", "render.foo")),
    # output
    scene_case("output.channels", ["Y", "depth"], names=("{spec}", "output.channels[1]", "'depth'"),
               id="scene:unknown channel"),
    scene_case("output.channels", ["Y", "Y_a"], names=("{spec}", "output.channels[1]", "'Y_a'")),
    scene_case("output.channels", [], names=("{spec}", "output.channels", "'Y'")),
    scene_case("output.channels", ["depth.Z"], names=("{spec}", "output.channels", "'Y'")),
    scene_case("output.channels", ["Y", "Y"], names=("{spec}", "output.channels", "repeat")),
    scene_case("output.channels", ["Y", "R"], names=("{spec}", "output.channels", "R, G, B")),
    scene_case("output.channels", "Y", names=("{spec}", "output.channels", "'Y'")),
    scene_case("output.format", "png", names=("{spec}", "output.format")),
    # iqm windows
    scene_case("iqm.grid", [20, 20], id="scene:windows too fine", names=("{spec}", "iqm.grid", "[20, 20]", "smaller")),
    scene_case("iqm.grid", [0, 2], names=("{spec}", "iqm.grid[0]", "0")), scene_case("iqm.grid", [2]),
    scene_case("iqm.windows_px", [[0, 0, 20, 20]], id="scene:window out of frame (its offsets)",
               names=("{spec}", "iqm.windows_px", "[[0, 0, 20, 20]]", "leaves the frame")),
    scene_case("iqm.windows_px", [[40, 40, 60, 60]], id="scene:window out of frame",
               names=("{spec}", "iqm.windows_px", "[[40, 40, 60, 60]]", "leaves the frame")),
    scene_case("iqm.windows_px", [[10, 10, 12, 12]], id="scene:window smaller than the offsets",
               names=("{spec}", "iqm.windows_px", "[[10, 10, 12, 12]]", "smaller")),
    scene_case("iqm.windows_px", [[30, 30, 10, 10]], id="scene:window reversed",
               names=("{spec}", "iqm.windows_px", "[[30, 30, 10, 10]]", "empty")),
    scene_case("iqm.windows_px", []), scene_case("iqm.windows_px", [[10, 10, 30]]),
    scene_case("iqm.Lc", 30, names=("{spec}", "iqm.grid", "(30, 2)")), scene_case("iqm.Lc", -1),
    scene_case("iqm.window_fraction", 0.5, names=("{spec}", "iqm.window_fraction")),
    # top level
    scene_case("foo", 1, names=("{spec}", "foo")), scene_case("name", ""),
    scene_case("kind", "scenes", names=("{spec}", "kind", "'scenes'")),
    # the command line's options on a scene spec
    Case("scene:--textures with a scene spec", SCENE_RENDER + ("--textures", "checker"),
         ("--textures", "{spec}", "'checker'"), scene={}),
    Case("scene:--step-mm 298 (the blur exceeds the frame)", SCENE_RENDER + ("--step-mm", "298"),
         ("{spec}", "motion.step_mm=298.0", "blur radius", "48 px"), scene={}),
    Case("scene:--step-mm 400 (the camera passes the background)", SCENE_RENDER + ("--step-mm", "400"),
         ("{spec}", "motion.step_mm=400.0", "800 mm"), scene={}),
    Case("scene:--resolution 8", SCENE_RENDER + ("--resolution", "8"), ("{spec}", "camera.resolution_px=[8, 8]"),
         scene={}),
    Case("scene:--spp 10^12", SCENE_RENDER + ("--spp", str(10**12)), ("render.spp", str(10**12)), scene={}),
    Case("scene:--renderer reference with an occluder", SCENE_RENDER + ("--renderer", "reference"),
         ("{spec}", "render.renderer='reference'", "occluder"), scene={**MITSUBA, "occluders": [OCCLUDER]}),
    Case("scene:--renderer reference with a slant", SCENE_RENDER + ("--renderer", "reference"),
         ("{spec}", "render.renderer='reference'", "background.slant_deg"),
         scene={**MITSUBA, "background.slant_deg": [0.0, 20.0]}),
    Case("scene:render into a defocus dataset", ("render", "{spec}", "--out", "{ds}", "--quiet"),
         ("{ds}", "different spec"), scene={}),
    Case("scene:render a defocus spec into a scene dataset", ("render", "{spec}", "--out", "{sceneds}", "--quiet"),
         ("{sceneds}", "different spec"), spec={}),
    Case("scene:render another scene spec into a scene dataset", ("render", "{spec}", "--out", "{sceneds}", "--quiet"),
         ("{sceneds}", "different spec"), scene={"background.distance_mm": 650.0}),
]

SCENE_DATASET_CASES = [
    # commands on folders that are not datasets
    Case("sceneds:export a folder without manifest", ("export", "{tmp}/empty_dir", "--out", "{out}"),
         ("{tmp}/empty_dir", "manifest"), setup="files"),
    Case("sceneds:export a missing folder", ("export", "{tmp}/nothere", "--out", "{out}"), ("{tmp}/nothere",)),
    Case("sceneds:export a file", ("export", "{tmp}/afile", "--out", "{out}"), ("{tmp}/afile",), setup="files"),
    # damaged scene datasets
    Case("sceneds:verify a corrupt frame", ("verify", "{sceneds}"), ("{sceneds}", "1 corrupt"), rc=3,
         setup="scene_flip", changes_ds=True, quick=True),
    Case("sceneds:analyze a corrupt frame", ("analyze", "{sceneds}"), ("{sceneds}", "does not verify", "sha256"),
         setup="scene_flip", changes_ds=True),
    Case("sceneds:export a corrupt frame", ("export", "{sceneds}", "--out", "{out}"),
         ("{sceneds}", "does not verify", "--trust-damaged"), setup="scene_flip", changes_ds=True),
    Case("sceneds:verify a missing frame", ("verify", "{sceneds}"), ("{sceneds}", "1 missing"), rc=3,
         setup="scene_missing", changes_ds=True),
    Case("sceneds:analyze a missing frame", ("analyze", "{sceneds}"), ("{sceneds}", "does not verify", "absent"),
         setup="scene_missing", changes_ds=True),
    Case("sceneds:verify an edited spec", ("verify", "{sceneds}"), ("spec_digest", "range_mm"), rc=3,
         setup="scene_edit_spec", changes_ds=True),
    Case("sceneds:verify an edited plate", ("verify", "{sceneds}"), ("plates[0]", "centre_mm"), rc=3,
         setup="scene_edit_plate", changes_ds=True),
    Case("sceneds:export an edited plate", ("export", "{sceneds}", "--out", "{out}"), ("{sceneds}", "does not verify"),
         setup="scene_edit_plate", changes_ds=True),
    Case("sceneds:verify a manifest without plates", ("verify", "{sceneds}"), ("manifest.json", "'plates'"),
         setup="scene_no_plates", changes_ds=True, rc=3),
    Case("sceneds:analyze a manifest without plates", ("analyze", "{sceneds}"), ("manifest.json", "'plates'"),
         setup="scene_no_plates", changes_ds=True),
    Case("sceneds:verify a manifest with a bad spec", ("verify", "{sceneds}"),
         ("background.distance_mm", "'far'"), rc=3, setup="scene_bad_spec", changes_ds=True),
    Case("sceneds:analyze a manifest with a bad spec", ("analyze", "{sceneds}"),
         ("{sceneds}", "background.distance_mm", "'far'"), setup="scene_bad_spec", changes_ds=True),
    # export's output folder and options
    Case("sceneds:export into the dataset", ("export", "{sceneds}", "--out", "{sceneds}/png"),
         ("--out", "{sceneds}/png", "lies inside the input dataset"), quick=True),
    Case("sceneds:export onto the dataset", ("export", "{sceneds}", "--out", "{sceneds}"),
         ("--out", "{sceneds}", "is the input dataset")),
    Case("sceneds:export onto the dataset's parent", ("export", "{sceneds}", "--out", "{tmp}"),
         ("--out", "{tmp}", "contains the input dataset")),
    Case("sceneds:export --out a file", ("export", "{sceneds}", "--out", "{tmp}/afile"), ("--out", "{tmp}/afile"),
         setup="files"),
    Case("sceneds:export --out below a file", ("export", "{sceneds}", "--out", "{tmp}/afile/x"),
         ("--out", "{tmp}/afile"), setup="files"),
    Case("sceneds:export --out a non-empty folder", ("export", "{sceneds}", "--out", "{tmp}/notes"),
         ("--out", "{tmp}/notes", "holds files the suite did not write", "thesis.tex"), setup="files"),
    Case("sceneds:export --channels Y,bogus", ("export", "{sceneds}", "--out", "{out}", "--channels", "Y,bogus"),
         ("--channels", "'bogus'")),
    Case("sceneds:export --channels Y_a (no halves)", ("export", "{sceneds}", "--out", "{out}", "--channels", "Y_a"),
         ("--channels", "'Y_a'")),
    Case("sceneds:export --channels ,", ("export", "{sceneds}", "--out", "{out}", "--channels", ","),
         ("--channels", "','")),
    Case("sceneds:export --format tiff", ("export", "{sceneds}", "--out", "{out}", "--format", "tiff"),
         ("--format", "'tiff'")),
    # analyze / report / ttc / dfd-report
    Case("sceneds:analyze --iqm-source debiased without halves", ("analyze", "{sceneds}", "--iqm-source", "debiased"),
         ("{sceneds}", "'debiased'", "Y_a")),
    Case("sceneds:analyze --method bogus", ("analyze", "{sceneds}", "--method", "bogus"), ("--method", "'bogus'")),
    Case("sceneds:report a scene dataset", ("report", "{sceneds}", "--out", "{out}"),
         ("{sceneds}", "holds a scene dataset, not a defocus dataset")),
    Case("sceneds:ttc a scene dataset", ("ttc", "{sceneds}", "--out", "{out}"),
         ("{sceneds}", "holds a scene dataset, not a time-to-collision sequence dataset")),
    Case("sceneds:dfd-report --out a file", ("dfd-report", "--out", "{tmp}/afile", "--data", "{out}", "--quiet"),
         ("--out", "{tmp}/afile"), setup="files"),
    Case("sceneds:dfd-report --data a file", ("dfd-report", "--out", "{out}", "--data", "{tmp}/afile", "--quiet"),
         ("--data", "{tmp}/afile"), setup="files"),
    Case("sceneds:dfd-report --out below a file", ("dfd-report", "--out", "{tmp}/afile/rep", "--data", "{out}",
                                                   "--quiet"), ("--out", "{tmp}/afile"), setup="files"),
]

CASES = SPEC_CASES + SEQ_CASES + SPEC_FILE_CASES + OPTION_CASES + OUTPUT_CASES + DATASET_CASES + SCENE_SPEC_CASES \
    + SCENE_DATASET_CASES


# -- inputs that are not errors, tried beside the bad ones (they must work) -------------------------
ACCEPTED = [
    # Two textures of one file stem in different folders get different frame folders.
    Case("ok:two textures of one stem", RENDER + ("--textures", "{tmp}/a/tex.png,{tmp}/b/tex.png"), (), rc=0,
         spec={}, setup="same_stem", fresh_out=False),
    # A featureless dataset (a constant image as the texture): analyze and report must not trace back.
    Case("ok:render a featureless texture", RENDER + ("--textures", "{tmp}/flat.png"), ("no contrast", "std/mean = 0"),
         rc=0, spec={}, setup="flat_png", fresh_out=False),
    # Values at the edge of the spec's ranges that are physically odd but valid.
    Case("ok:aperture_radius_mm = 1e-300 (a pinhole)", RENDER, (), rc=0, spec={"camera.aperture_radius_mm": 1e-300},
         fresh_out=False),

]


# -- fixtures: small datasets rendered once (in-process, reference renderer) --------------------------
def _render(spec_dict, out, *, analyse=True):
    from vtcsuite.analysis.pipeline import analyze_dataset
    from vtcsuite.render.job import render_dataset
    from vtcsuite.scenes.spec import parse_spec

    render_dataset(parse_spec(spec_dict, source=f"{out}.toml").check_textures(), out, progress=False)
    if analyse:
        analyze_dataset(out)
    return out


def _render_sequence(seq_dict, out):
    from vtcsuite.render.sequence import render_sequence
    from vtcsuite.scenes.sequence import parse_sequence_spec

    render_sequence(parse_sequence_spec(seq_dict, source=f"{out}.toml"), out, progress=False)
    return out


def _render_scene(scene_dict, out):
    """A scene dataset (kind = "scene"), rendered in this process and analysed (``analysis.json``)."""
    from vtcsuite.analysis.scene_pipeline import analyze_scene_dataset
    from vtcsuite.datasets import analysis_output
    from vtcsuite.fileio import to_jsonable, write_json_atomic
    from vtcsuite.render.scene import render_scene_dataset
    from vtcsuite.scenes.scene import parse_scene_spec

    render_scene_dataset(parse_scene_spec(scene_dict, source=f"{out}.toml").check_textures(), out, progress=False,
                         in_process=True)
    a = analyze_scene_dataset(out)
    with analysis_output(out):  # as `vtcsuite analyze` writes it (the dataset's inventory lists it)
        write_json_atomic(Path(out) / "analysis.json", to_jsonable(a))
    return out


def make_world(base: Path) -> dict:
    """The datasets the cases start from: ``ds`` (analysed), ``other_frames`` and ``other_textures`` (analysed
    datasets that do not match ``ds``), ``changed`` (``ds`` re-rendered with another aperture after the
    analysis, the old analysis put back), ``seqds`` (a sequence dataset), ``sceneds`` (a scene dataset of
    :data:`SCENE`, analysed)."""
    import contextlib
    import io

    from vtcsuite.cli import main

    w = {"ds": _render(BASE, base / "ds"),
         "other_frames": _render(edited(BASE, {"trajectory.step_mm": 200.0}), base / "other_frames"),
         "other_textures": _render(edited(BASE, {"target.textures": ["noise_b100"]}), base / "other_textures"),
         "seqds": _render_sequence(SEQ, base / "seqds"), "sceneds": _render_scene(SCENE, base / "sceneds")}
    changed = base / "changed"
    shutil.copytree(w["ds"], changed)
    spec = base / "changed.toml"
    spec.write_text(to_toml(edited(BASE, {"camera.aperture_radius_mm": 6.0})))
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert main(["render", str(spec), "--out", str(changed), "--overwrite", "--quiet"]) == 0
    assert not (changed / "analysis.json").exists()  # --overwrite removed the old analysis...
    shutil.copy2(w["ds"] / "analysis.json", changed / "analysis.json")  # ...which a user copies back
    if (w["ds"] / "analysis").is_dir():
        shutil.copytree(w["ds"] / "analysis", changed / "analysis")
    w["changed"] = changed
    return w


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return make_world(tmp_path_factory.mktemp("bad_input_world"))


def snapshot(root) -> dict:
    """Every file below ``root`` and its SHA-256 (the lock excepted: it holds a pid)."""
    from vtcsuite.fileio import sha256_file

    root = Path(root)
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(root.rglob("*")) if p.is_file()
            and p.name != ".lock"}


# -- setups: the files a case needs ------------------------------------------------------------------
def _png(path, img):
    import skimage.io

    path.parent.mkdir(parents=True, exist_ok=True)
    skimage.io.imsave(str(path), img, check_contrast=False)


def _files(tmp, world):
    (tmp / "bin.toml").write_bytes(b"\x00\x01\xff\xfe binary")
    (tmp / "empty.toml").write_text("")
    (tmp / "invalid.toml").write_text('name = "x"\n[camera\n')
    (tmp / "afile").write_text("a file, not a folder\n")
    (tmp / "notes.png").write_text("this is text, not an image\n")
    _png(tmp / "grey.png", np.full((32, 32), 128, np.uint8))
    _png(tmp / "tiny.png", np.full((4, 4), 128, np.uint8))
    good = (np.random.default_rng(0).random((64, 64)) * 255).astype(np.uint8)
    _png(tmp / "whole.png", good)
    data = (tmp / "whole.png").read_bytes()
    (tmp / "truncated.png").write_bytes(data[: len(data) // 2])
    (tmp / "notes").mkdir()
    (tmp / "notes" / "thesis.tex").write_text("\\documentclass{article}\n")
    (tmp / "empty_dir").mkdir()


def _immutable(path, on: bool) -> bool:
    r = subprocess.run(["chattr", "-R" if path.is_dir() else "-f", ("+" if on else "-") + "i", str(path)],
                       capture_output=True, check=False)
    return r.returncode == 0


def _readonly(tmp, world):
    (tmp / "ro").mkdir()
    if not _immutable(tmp / "ro", True):
        pytest.skip("chattr +i is not supported here (root ignores permission bits): see test_permission_refused")
    return [tmp / "ro"]


def _readonly_ds(tmp, world):
    ds = tmp / "ro_ds"
    shutil.copytree(world["ds"], ds)
    (ds / "analysis.json").unlink()
    if not _immutable(ds, True):
        pytest.skip("chattr +i is not supported here (root ignores permission bits): see test_permission_refused")
    return [ds]


def _edit_manifest(tmp, world, edit):
    m = tmp / "ds" / "manifest.json"
    doc = json.loads(m.read_text())
    edit(doc)
    m.write_text(json.dumps(doc, indent=1))


def _no_spec(tmp, world):
    _edit_manifest(tmp, world, lambda d: d.pop("spec"))


def _edit_focus(tmp, world):
    _edit_manifest(tmp, world, lambda d: d["spec"]["camera"].update(focus_distance_mm=100.0))


def _truncate_frame(tmp, world):
    f = min((tmp / "ds" / "frames").rglob("*.exr"))
    f.write_bytes(f.read_bytes()[:200])


def _unanalysed(tmp, world):
    shutil.copytree(world["ds"], tmp / "unanalysed")
    (tmp / "unanalysed" / "analysis.json").unlink()
    shutil.rmtree(tmp / "unanalysed" / "analysis", ignore_errors=True)


def _rerendered(tmp, world):
    shutil.rmtree(tmp / "ds")
    shutil.copytree(world["changed"], tmp / "ds")


def _damage_seq(tmp, world):
    f = min((tmp / "seqds").rglob("*.exr"))
    b = bytearray(f.read_bytes())
    b[-100] ^= 0xFF
    f.write_bytes(bytes(b))


def _same_stem(tmp, world):
    rng = np.random.default_rng(1)
    for sub in ("a", "b"):
        _png(tmp / sub / "tex.png", (rng.random((64, 64)) * 255).astype(np.uint8))


def _featureless(tmp, world, analyse=False):
    _png(tmp / "flat.png", np.full((64, 64), 128, np.uint8))
    _render(edited(BASE, {"target.textures": [str(tmp / "flat.png")]}), tmp / "flat_ds", analyse=analyse)


def _scene_manifest(tmp, edit):
    m = tmp / "sceneds" / "manifest.json"
    doc = json.loads(m.read_text())
    edit(doc)
    m.write_text(json.dumps(doc, indent=1))


def _scene_flip(tmp, world):
    f = sorted((tmp / "sceneds" / "frames").glob("*.exr"))[1]
    b = bytearray(f.read_bytes())
    b[-100] ^= 0xFF
    f.write_bytes(bytes(b))


def _scene_missing(tmp, world):
    sorted((tmp / "sceneds" / "frames").glob("*.exr"))[2].unlink()


def _scene_edit_spec(tmp, world):
    _scene_manifest(tmp, lambda d: d["spec"]["background"].update(distance_mm=650.0))


def _scene_edit_plate(tmp, world):
    _scene_manifest(tmp, lambda d: d["plates"][0]["centre_mm"].__setitem__(2, 610.0))


def _scene_no_plates(tmp, world):
    _scene_manifest(tmp, lambda d: d.pop("plates"))


def _scene_bad_spec(tmp, world):
    _scene_manifest(tmp, lambda d: d["spec"]["background"].update(distance_mm="far"))


SETUPS = {
    "scene_flip": _scene_flip, "scene_missing": _scene_missing, "scene_edit_spec": _scene_edit_spec,
    "scene_edit_plate": _scene_edit_plate, "scene_no_plates": _scene_no_plates, "scene_bad_spec": _scene_bad_spec,
    "files": _files, "readonly": _readonly, "readonly_ds": _readonly_ds, "no_spec": _no_spec,
    "bad_json": lambda t, w: (t / "ds" / "manifest.json").write_text("{not json"),
    "json_list": lambda t, w: (t / "ds" / "manifest.json").write_text("[]"),
    "empty_manifest": lambda t, w: (t / "ds" / "manifest.json").write_text(""),
    "edit_focus": _edit_focus, "truncate_frame": _truncate_frame, "unanalysed": _unanalysed,
    "rerendered": _rerendered, "damage_seq": _damage_seq, "same_stem": _same_stem, "featureless": _featureless,
    "featureless_analysed": lambda t, w: _featureless(t, w, analyse=True),
    "flat_png": lambda t, w: _png(t / "flat.png", np.full((64, 64), 128, np.uint8)),
}


@dataclass
class Prepared:
    argv: list
    names: list
    subs: dict
    watched: dict = field(default_factory=dict)  # folder -> snapshot before the run
    immutable: list = field(default_factory=list)


def prepare(case: Case, tmp: Path, world: dict) -> Prepared:
    """Write the case's files below ``tmp`` (a fresh folder) and resolve its placeholders."""
    subs = {"tmp": str(tmp), "out": str(tmp / "new" / "out"), "other_frames": str(world["other_frames"]),
            "other_textures": str(world["other_textures"])}
    text = " ".join(case.argv) + (case.setup or "")
    if "{ds}" in text or case.setup in ("no_spec", "bad_json", "json_list", "empty_manifest", "edit_focus",
                                        "truncate_frame", "rerendered"):
        shutil.copytree(world["ds"], tmp / "ds")
        subs["ds"] = str(tmp / "ds")
    if "{seqds}" in text:
        shutil.copytree(world["seqds"], tmp / "seqds")
        subs["seqds"] = str(tmp / "seqds")
    if "{sceneds}" in text or (case.setup or "").startswith("scene_"):
        shutil.copytree(world["sceneds"], tmp / "sceneds")
        subs["sceneds"] = str(tmp / "sceneds")
    if case.spec is not None or case.seq is not None or case.scene is not None:
        d = edited(BASE, case.spec) if case.spec is not None else edited(SEQ, case.seq) if case.seq is not None \
            else edited(SCENE, case.scene)
        (tmp / "spec.toml").write_text(to_toml(d))
        subs["spec"] = str(tmp / "spec.toml")
    immutable = []
    if case.setup:
        made = SETUPS[case.setup](tmp, world)
        immutable = made if isinstance(made, list) else []
    p = Prepared([a.format(**subs) for a in case.argv], [n.format(**subs) for n in case.names], subs,
                 immutable=immutable)
    for key in ("ds", "seqds", "sceneds", "other_frames", "other_textures"):
        if key in subs and not (case.changes_ds and key in ("ds", "seqds", "sceneds")):
            p.watched[subs[key]] = snapshot(subs[key])
    for q in immutable:
        p.watched[str(q)] = snapshot(q)
    return p


def release(p: Prepared) -> None:
    for q in p.immutable:
        _immutable(q, False)


# -- running a command --------------------------------------------------------------------------------
def run_subprocess(argv, timeout_s=300):
    """``(exit code, stdout, stderr)`` of ``python -m vtcsuite ARGV`` in its own session; its process
    group is killed afterwards, whatever happened."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("VTCSUITE_TEST_")}
    proc = subprocess.Popen([sys.executable, "-m", "vtcsuite", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO, env=env, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        out, err = "", f"TIMEOUT after {timeout_s} s"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    return proc.returncode if not err.startswith("TIMEOUT") else -999, out, err


def run_in_process(argv):
    import contextlib
    import io

    from vtcsuite.cli import main

    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    try:
        os.chdir(REPO)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(list(argv))
    finally:
        os.chdir(cwd)
    return rc, out.getvalue(), err.getvalue()


ALLOWED_EXTRA_LINES = ("analysing ", "warning: ", "note: ")  # argument errors are one line: no usage block


def judge(case: Case, p: Prepared, rc, out, err) -> list:
    """Every broken promise of one run, as text (empty: the case passes)."""
    from vtcsuite.cli import COMMANDS

    bad = []
    if "Traceback (most recent call last)" in err or "Traceback (most recent call last)" in out:
        bad.append("traceback")
    if "internal error" in err:
        bad.append("internal error")
    if rc != case.rc:
        bad.append(f"exit {rc}, expected {case.rc}")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if case.rc == 2:
        # argparse's top-level parser reports unrecognized arguments as "vtcsuite: error: ..."
        prefixes = (f"vtcsuite {p.argv[0]}: error: ", "vtcsuite: error: ") if p.argv[0] in COMMANDS else \
            ("vtcsuite: error: ",)
        if not lines or not lines[-1].startswith(prefixes):
            bad.append("last line of stderr is not the error line")
        elif any(not ln.startswith(ALLOWED_EXTRA_LINES) for ln in lines[:-1]):
            bad.append("more than one line of message")
        message = lines[-1] if lines else ""
    else:
        message = out + err
    missing = [n for n in p.names if n not in message]
    if missing:
        bad.append(f"message does not name {missing}")
    for folder, before in p.watched.items():
        if snapshot(folder) != before:
            bad.append(f"{folder} changed")
    if case.fresh_out and Path(p.subs["out"]).exists():
        bad.append(f"{p.subs['out']} was created")
    if case.fresh_out and Path(p.subs["out"]).parent.exists():
        bad.append(f"{Path(p.subs['out']).parent} was created")
    return bad


def try_case(case: Case, tmp: Path, world: dict, runner) -> tuple:
    """``(problems, exit code, message line)`` of one case."""
    p = prepare(case, tmp, world)
    try:
        rc, out, err = runner(p.argv)
        problems = judge(case, p, rc, out, err)
    finally:
        release(p)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return problems, rc, (lines[-1] if lines else out.strip().splitlines()[-1:] or [""])


def params(cases):
    return [pytest.param(c, id=c.id, marks=[pytest.mark.xfail(strict=True, reason=c.known)] if c.known else [])
            for c in cases]


QUICK = [c for c in CASES if c.quick]
SLOW = [c for c in CASES if not c.quick]


@pytest.mark.parametrize("case", params(CASES))
def test_bad_input_in_process(case, world, tmp_path):
    """The whole table through :func:`vtcsuite.cli.main`: exit 2 (1), one line naming the input, nothing damaged."""
    problems, _, line = try_case(case, tmp_path, world, run_in_process)
    assert problems == [], f"{case.id}: {problems}; stderr: {line}"


@pytest.mark.parametrize("case", params(QUICK))
def test_bad_input_subprocess_quick(case, world, tmp_path):
    """A representative subset (some cases of every kind) as a user runs it: ``python -m vtcsuite``."""
    problems, _, line = try_case(case, tmp_path, world, run_subprocess)
    assert problems == [], f"{case.id}: {problems}; stderr: {line}"


@pytest.mark.slow
@pytest.mark.parametrize("case", params(SLOW))
def test_bad_input_subprocess(case, world, tmp_path):
    problems, _, line = try_case(case, tmp_path, world, run_subprocess)
    assert problems == [], f"{case.id}: {problems}; stderr: {line}"


@pytest.mark.parametrize("case", params(ACCEPTED))
def test_odd_but_valid_input_works(case, world, tmp_path):
    """Inputs that look wrong but are valid render (exit 0) and verify cleanly; two textures of one file stem
    get two frame folders."""
    p = prepare(case, tmp_path, world)
    rc, _, err = run_in_process(p.argv)
    assert "internal error" not in err and rc == 0, err
    assert all(n in err for n in p.names), (p.names, err)  # the warnings a valid but odd input deserves
    assert run_in_process(["verify", p.subs["out"]])[0] == 0
    folders = sorted(q.name for q in (Path(p.subs["out"]) / "frames").iterdir())
    assert len(folders) == len(p.argv[p.argv.index("--textures") + 1].split(",")) if "--textures" in p.argv \
        else len(BASE["target"]["textures"])


# -- operating-system faults a test cannot cause for real: simulated in-process ---------------------
def _spec_file(tmp_path, **over):
    path = tmp_path / "spec.toml"
    path.write_text(to_toml(edited(BASE, over)))
    return path


def test_disk_full_while_rendering_keeps_committed_frames_and_resumes(tmp_path, monkeypatch, capsys):
    """ENOSPC at the fsync of the 3rd frame: exit 2, one line naming the file and the full disk; the frames
    committed before are valid (verify lists only missing ones); the rerun on a freed disk completes."""
    from vtcsuite.cli import main
    from vtcsuite.datasets import open_dataset

    spec, out = _spec_file(tmp_path), tmp_path / "ds"
    real_fsync, calls = os.fsync, {"frames": 0}

    def fsync(fd):
        name = os.readlink(f"/proc/self/fd/{fd}") if os.path.exists(f"/proc/self/fd/{fd}") else ""
        if name.endswith(".tmp") and ".exr." in name:
            calls["frames"] += 1
            if calls["frames"] == 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), name)
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("warning: ")]
    assert len(err) == 1 and err[0].startswith("vtcsuite render: error: no space left on the device: ")
    assert str(out) in err[0]
    missing, corrupt = open_dataset(out).verify()
    assert corrupt == [] and len(missing) == 3  # 2 of 5 frames committed, none damaged
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert main(["render", str(spec), "--out", str(out), "--quiet"]) == 0
    assert open_dataset(out).verify() == ([], [])


def test_disk_full_while_writing_the_analysis(tmp_path, world, monkeypatch, capsys):
    """ENOSPC while ``analyze`` writes analysis.json: exit 2, one line naming the file; the dataset verifies."""
    from vtcsuite import fileio
    from vtcsuite.cli import main

    ds = tmp_path / "ds"
    shutil.copytree(world["ds"], ds)
    frames = snapshot(ds / "frames")
    real = fileio.commit_atomic

    def commit(tmp, path, **kw):
        if Path(path).name == "analysis.json":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))
        return real(tmp, path, **kw)

    monkeypatch.setattr(fileio, "commit_atomic", commit)
    rc = main(["analyze", str(ds)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("analysing ")]
    assert rc == 2 and len(err) == 1 and "no space left on the device" in err[0] and str(ds) in err[0]
    assert snapshot(ds / "frames") == frames and main(["verify", str(ds)]) == 0


@pytest.mark.parametrize("argv", [["analyze", "{ds}"], ["report", "{ds}", "--out", "{tmp}/rep"],
                                  ["theory", "--out", "{tmp}/th"]])
def test_permission_refused(tmp_path, world, monkeypatch, capsys, argv):
    """EACCES (what a read-only folder gives a user who is not root) on every temporary file a command
    creates: exit 2, one line naming the path; nothing of the dataset changed."""
    from vtcsuite.cli import main

    ds = tmp_path / "ds"
    shutil.copytree(world["ds"], ds)
    before = snapshot(ds)
    real = tempfile.mkstemp

    def mkstemp(*a, **kw):
        d = kw.get("dir")
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(d))

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    rc = main([a.format(ds=ds, tmp=tmp_path) for a in argv])
    monkeypatch.setattr(tempfile, "mkstemp", real)
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("analysing ")]
    assert rc == 2 and len(err) == 1 and "Permission denied: " in err[0] and str(tmp_path) in err[0], err
    assert snapshot(ds) == before


# -- the sweep as a table, with the counts the closing note quotes ------------------------------------
def main_table(mode="subprocess", select=""):  # pragma: no cover - a report, not a test
    base = Path(tempfile.mkdtemp(prefix="vtc_bad_input_"))
    world = make_world(base)
    runner = run_in_process if mode == "in-process" else run_subprocess
    counts = {"tried": 0, "clear": 0, "traceback": 0, "internal": 0, "known": 0}
    for i, c in enumerate(CASES):
        if select and select not in c.id:
            continue
        tmp = base / f"case{i:03d}"
        tmp.mkdir()
        problems, rc, line = try_case(c, tmp, world, runner)
        counts["tried"] += 1
        counts["clear"] += not problems
        counts["traceback"] += "traceback" in problems
        counts["internal"] += "internal error" in problems
        counts["known"] += bool(c.known)
        print(f"{'ok  ' if not problems else 'FAIL'} rc={rc} {c.id}: {problems or ''}\n       {line[:240]}")
    print(counts)
    shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":  # pragma: no cover
    main_table(*sys.argv[1:])

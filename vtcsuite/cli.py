"""The ``vtcsuite`` command line (the top layer: it imports everything below, nothing imports it; each command
imports its own modules when it runs, so that start-up is what that command needs).

Subcommands are the entries of :data:`COMMANDS` (name -> :class:`Command`), listed in the order
``vtcsuite --help`` shows them (the main job first). Options are parsed by argparse with ``type=``
callables, so a bad value (``--seed abc``) is a usage error naming the option.

One error path, one exit status per kind of failure. Bad input (:class:`~vtcsuite.errors.VtcsuiteError`,
``ValueError`` from a spec or a dataset, every ``OSError`` a user can cause: a missing file, a
read-only folder, a full disk, a path below a file; an argument error; a file the suite would not
replace) prints one line ``vtcsuite COMMAND: error: MESSAGE`` and exits 2. ``verify`` of a dataset
that does not verify exits 3 (:data:`EXIT_DAMAGED`); a worker process killed by the system while
rendering, 4 (:data:`EXIT_WORKER_LOST`). Anything else is an internal fault: one line and exit 1.
``--debug`` shows the traceback. SIGINT exits 130 and SIGTERM 143, after the frame jobs have stopped
their workers. Options are never abbreviated (``--ov`` is not ``--overwrite``).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import signal
import sys
import threading
import time
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict

from vtcsuite.errors import DatasetError, UsageError, VtcsuiteError, WorkerLostError
from vtcsuite.fileio import output_folder_problem, require_output_scope, to_jsonable, write_json_atomic
from vtcsuite.outputs import output_folder, preflight
from vtcsuite.scenes.kinds import (
    SPEC_KINDS,
    dataset_kind_of,
    kind_of_spec,
    kind_of_spec_data,
    wrong_dataset_kind,
    wrong_spec_kind,
)

__all__ = ["COMMANDS", "EXIT_DAMAGED", "EXIT_WORKER_LOST", "Command", "UsageError", "build_parser", "main"]


# -- argparse type= callables: a bad value is a usage error that names the option -------------
def _int_at_least(minimum: int, what: str):
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            v = None
        if v is None or v < minimum:
            raise argparse.ArgumentTypeError(f"must be a {what} integer, got {s!r}")
        return v
    return parse


positive_int = _int_at_least(1, "positive")
nonnegative_int = _int_at_least(0, "non-negative")


def spp_value(s: str):
    """``--spp``: a positive integer, or ``auto`` (convergence-controlled rendering, see the spec's
    ``render.target_iqm_bias``)."""
    return "auto" if s == "auto" else positive_int(s)


def positive_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {s!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {s!r}")
    return v


def pyramid_levels(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        v = None
    if v is None or not 1 <= v <= 6:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 6] (pyramid levels), got {s!r}")
    return v


def set_value(s: str):
    """``--set table.key=value``: ``(dotted key, value)``, the value parsed as TOML (``64``, ``0.5``, ``"auto"``,
    ``[320, 240]``, ``true``); a bare word that is not TOML (``reference``) is taken as that string."""
    key, sep, raw = s.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE with a dotted key (e.g. render.spp=64), got {s!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if not raw or any(c in raw for c in "\"'[]{}=,#"):
            raise argparse.ArgumentTypeError(f"{key}: {raw!r} is not a TOML value (strings need quotes when they hold "
                                             "punctuation: --set 'target.textures=[\"a.png\"]')") from None
        value = raw
    return key, value


def _set_arg(p) -> None:
    p.add_argument("--set", dest="set_values", action="append", type=set_value, default=[], metavar="KEY=VALUE",
                   help="override one spec value (dotted key, TOML value; repeatable), e.g. --set iqm.Lc=3 --set "
                        "camera.resolution_px=[320,240]; the shortcut options are spelled onto these")


def _overrides(args, shortcuts: dict, spec=None) -> dict:
    """The spec overrides of a command line: its shortcut options (``{dotted key: value or None}``) and
    every ``--set``, which may not contradict a shortcut. When ``render.spp`` becomes a number on a spec
    whose ``spp = "auto"``, the auto-only keys the spec sets lose their meaning: they are dropped, with
    a one-line note on stderr."""
    from vtcsuite.scenes.spec import drop_auto_only

    over = {k: v for k, v in shortcuts.items() if v is not None}
    for key, value in getattr(args, "set_values", None) or []:
        if key in over and over[key] != value:
            raise UsageError(f"--set {key}={value!r} contradicts the shortcut option that sets {key} = {over[key]!r}")
        over[key] = value
    if spec is not None:
        over, dropped = drop_auto_only(spec.data, over)
        if dropped:
            print(f"note: render.spp = {over['render.spp']!r} replaces \"auto\": dropped {', '.join(dropped)} (they "
                  "apply to spp = \"auto\" only)", file=sys.stderr)
    return over


def _with_set(args, spec, shortcuts=None):
    """``spec`` with the command line's ``--set`` values (and ``shortcuts``) applied, or ``spec`` itself."""
    over = _overrides(args, shortcuts or {}, spec)
    return spec.with_overrides(over) if over else spec


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (``vtcsuite COMMAND: error: ...; see --help``), exit 2, and
    no abbreviated options (``--ov`` is not ``--overwrite``)."""

    def __init__(self, *a, **kw):
        kw["allow_abbrev"] = False
        super().__init__(*a, **kw)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


#: ``vtcsuite verify``'s exit status for a dataset that does not verify (bad input is 2, an internal fault 1).
EXIT_DAMAGED = 3
#: A worker process was killed by the system (out of memory, a signal) while it rendered; the frames committed
#: before are valid and a rerun resumes.
EXIT_WORKER_LOST = 4


@dataclass(frozen=True)
class Command:
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# -- reproduce (the main job) ---------------------------------------------------------------------
def _reproduce_args(p):
    from vtcsuite.experiments.paper import PROFILE_ABOUT

    about = {k: v.replace("%", "%%") for k, v in PROFILE_ABOUT.items()}  # argparse %-formats help texts
    g = p.add_mutually_exclusive_group()
    g.add_argument("--smoke", action="store_true", help="the end-to-end check of the tests, a minute or less: "
                                                        + about["smoke"])
    g.add_argument("--quick", action="store_true", help="the default: " + about["quick"])
    g.add_argument("--full", action="store_true", help="paper scale: " + about["full"])
    p.add_argument("--out", default=None, help="work folder for datasets (default: out/reproduce-PROFILE)")
    p.add_argument("--report", default=None, help="report folder (default: reports/paper for --quick, "
                                                  "OUT/report for --full)")
    p.add_argument("--ttc-report", default=None, help="folder of the TTC report the paper report links to (default: "
                                                      "a sibling `ttc` of the report folder where that folder's parent "
                                                      "has the suite's landing page, e.g. reports/ttc; else REPORT/ttc)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _overwrite_arg(p)


def _reproduce_run(args) -> int:
    from vtcsuite.experiments.paper import PROFILES, check_ttc_dir, default_ttc_dir, reproduce

    profile = "full" if args.full else "smoke" if args.smoke else "quick"
    out = args.out or f"out/reproduce-{profile}"
    report = args.report or ("reports/paper" if profile == "quick" else f"{out}/report")
    ttc = args.ttc_report or str(default_ttc_dir(report))
    check_ttc_dir(ttc, report, out, profile, given=args.ttc_report is not None)
    folders = [("--out", out), ("--report", report)] + ([("--ttc-report", ttc)] if PROFILES[profile].ttc else [])
    with _writing(args, *folders, reports=[f for _, f in folders[1:]]):
        path = reproduce(profile=profile, out=out, report_dir=report, progress=not args.quiet, ttc_dir=ttc)
    print(Path(path) / "summary.md")
    return 0


# -- render / verify ------------------------------------------------------------------------------
def _render_args(p):
    p.add_argument("spec", help="spec TOML file, or a built-in spec name (e.g. paper)")
    p.add_argument("--out", required=True, help="dataset folder (created; resumed if it holds this spec's dataset)")
    p.add_argument("--resolution", type=positive_int, help="image width in px (height keeps the aspect ratio)")
    p.add_argument("--spp", type=spp_value, help="samples per pixel (Mitsuba), or auto: rounds until the estimated "
                                                 "IQM bias is below render.target_iqm_bias")
    p.add_argument("--textures", help="comma-separated texture names or paths (default: the spec's)")
    p.add_argument("--step-mm", type=positive_float, help="distance step in mm")
    p.add_argument("--renderer", choices=["mitsuba", "reference"])
    p.add_argument("--seed", type=nonnegative_int, help="sampler seed")
    p.add_argument("--overwrite", action="store_true", help="replace a dataset made from a different spec (only the "
                                                             "files the suite wrote are removed; any other file is kept)")
    _set_arg(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _resolution(spec, width):
    if width is None:
        return None
    w, h = spec.camera.resolution_px
    return [width, max(1, int(round(width * h / w)))]


def spec_from_args(args, source=None):
    """The spec ``args.spec`` names with the command line's overrides: a defocus spec, or a scene spec
    (``kind = "scene"``: ``--step-mm`` is the camera's advance per frame; ``--textures`` is refused,
    since a scene names a texture per plate). ``source``: ``read_toml(args.spec)`` when the caller has it."""
    from vtcsuite.scenes.spec import read_toml

    raw, path = source if source is not None else read_toml(args.spec)
    kind = kind_of_spec_data(raw, str(path))
    if kind.renderer is None or kind.command != "vtcsuite render":
        raise wrong_spec_kind(path, kind)
    keys = dict(kind.shortcuts)
    spp, renderer, seed = (getattr(args, k, None) for k in ("spp", "renderer", "seed"))
    resolution, step_mm, tex = (getattr(args, k, None) for k in ("resolution", "step_mm", "textures"))
    spec = kind.part("loader")(args.spec)
    textures = None
    if tex is not None:
        if "textures" not in keys:
            raise UsageError(f"--textures {tex!r} applies to defocus specs; {kind.what} {args.spec!r} names a texture "
                             "per plate (background.texture, occluders[i].texture)")
        textures = [t.strip() for t in tex.split(",") if t.strip()]
        if not textures:
            raise UsageError(f"--textures {tex!r} names no texture (leave the option out for the spec's)")
    shortcuts = {"render.spp": spp, "render.renderer": renderer, "render.seed": seed,
                 "camera.resolution_px": _resolution(spec, resolution), keys["step_mm"]: step_mm}
    if "textures" in keys:
        shortcuts[keys["textures"]] = textures
    over = _overrides(args, shortcuts, spec)
    return spec.with_overrides(over) if over else spec


def _warm_reference_kernels(args, raw):
    """A started thread loading the reference renderer's compiled kernel (:func:`vtcsuite.render.reference.warm_up`)
    when ``args`` render the defocus spec ``raw`` (its TOML table) with it, else None: numba's first call (about
    0.5 s) then overlaps the decoding of the spec's textures (a 4096^2 PNG: 0.5-0.8 s) instead of following it.
    Anything unusual (a table that is not one, another kind) starts nothing: the command's own checks report it."""
    import threading

    try:
        renderer = getattr(args, "renderer", None) or (raw.get("render") or {}).get("renderer")
        if raw.get("kind", "defocus") != "defocus" or renderer != "reference":
            return None
    except Exception:  # noqa: BLE001 - reported by spec_from_args
        return None

    def load():
        try:
            from vtcsuite.render.reference import warm_up

            warm_up()
        except Exception:  # noqa: BLE001 - only a head start: the frame's own call compiles what it needs
            return

    thread = threading.Thread(target=load, name="vtcsuite-kernel-warm-up", daemon=True)
    thread.start()
    return thread


def _render_run(args) -> int:
    from vtcsuite.scenes.spec import read_toml

    source = read_toml(args.spec)  # read once: what the warm-up looks at is the spec the command renders
    warm = _warm_reference_kernels(args, source[0])
    try:
        spec = spec_from_args(args, source)
    finally:
        while warm is not None and warm.is_alive():  # before an error's exit too (no compiler left at shutdown);
            warm.join(0.1)  # in steps, so that a Ctrl-C still interrupts it
    render = kind_of_spec(spec).part("renderer")
    s = render(spec, args.out, overwrite=args.overwrite, progress=not args.quiet)
    print(f"{s['out']}: {s['rendered']} frames rendered, {s['skipped']} kept, {s['total']} in all "
          f"({s['seconds']:.1f} s, renderer {spec.render.renderer}"
          f"{', variant ' + s['variant'] if s['variant'] else ''})")
    return 0


def _verify_args(p):
    p.add_argument("dir", help="dataset folder, or a set of scene datasets made by `vtcsuite generate` (each scene "
                               "it lists is verified)")


def _verify_set(root: Path) -> int:
    """``vtcsuite verify`` of a generated set: every scene its ``generate.json`` lists, one line per scene that
    does not verify cleanly (its first findings), then a summary; exit 0 when every scene verifies."""
    from vtcsuite.datasets import require_verified
    from vtcsuite.training import GENERATE_INDEX, find_scene_datasets, generate_listing

    listing = generate_listing(root) or []
    unfinished = [(p, st) for p, st in listing if st is not None and st != "complete"]
    open_ = {p for p, _ in unfinished}
    missing = [p for p, _ in listing if p not in open_ and not (p / "manifest.json").is_file()]
    t0 = time.perf_counter()
    if unfinished or missing:  # a run stopped or failed, a scene gone: the others verified, these named
        for p, st in unfinished:
            print(f"incomplete  {p.name}: status {st!r} in {GENERATE_INDEX} (finish it with vtcsuite generate, which "
                  "resumes)")
        for p in missing:
            print(f"missing  {p.name}: listed in {GENERATE_INDEX}, no dataset there")
        gone = set(missing)
        scenes = [p for p, _ in listing if p not in open_ and p not in gone]
    else:
        scenes = find_scene_datasets(root)
    bad = stale = 0
    for d in scenes:
        try:
            r = require_verified(d, stamp="refresh", trust_damaged=True, command="verify")
        except DatasetError as exc:
            bad += 1
            print(f"invalid  {d.name}: {_one_line(exc)}")
            continue
        stale += bool(r.stale)
        if not r.clean:
            bad += 1
            lines = r.lines()
            print(f"damaged  {d.name}: {'; '.join(lines[:3])}{f' (and {len(lines) - 3} more)' if len(lines) > 3 else ''}")
    short = (f"; the set is incomplete: {len(unfinished) + len(missing)} of its {len(listing)} scenes unfinished "
             "or missing" if unfinished or missing else "")
    line = (f"{root}: {len(scenes) - bad}/{len(scenes)} scene datasets verify cleanly"
            f"{f', {stale} made by an older method (stale)' if stale else ''}{short} "
            f"({time.perf_counter() - t0:.1f} s); "
            + ("`vtcsuite verify SCENE_FOLDER` lists a scene's findings" if bad else
               "every frame of those read in full" if unfinished or missing else "every frame read in full"))
    failed = bad or unfinished or missing
    print(line, file=sys.stderr if failed else sys.stdout)
    return EXIT_DAMAGED if failed else 0


def _verify_run(args) -> int:
    """One line per problem (``missing``, ``corrupt``, ``stray``, ``invalid``) and per warning
    (``warning``: a stale temporary file), then a summary; exit 0 when the dataset verifies cleanly,
    :data:`EXIT_DAMAGED` (3) when it does not (1 stays an internal fault, 2 bad input)."""
    from vtcsuite.datasets import require_verified

    if not (Path(args.dir) / "manifest.json").is_file():
        if (Path(args.dir) / "generate.json").is_file():
            return _verify_set(Path(args.dir))
        raise UsageError(f"{args.dir}: no manifest.json (not a dataset folder) and no generate.json (not a generated set)")
    try:  # always the full check; a clean one leaves the verified stamp that lets open_frames re-open fast
        r = require_verified(args.dir, stamp="refresh", trust_damaged=True, command="verify")
    except DatasetError as exc:  # a manifest that cannot be read at all: the dataset is damaged
        print(f"invalid  {_one_line(exc)}")
        print(f"{args.dir}: does not verify (its manifest cannot be read)", file=sys.stderr)
        return EXIT_DAMAGED
    for kind, line in r.tagged():
        print(f"{kind:<8} {line}")
    print(r.summary(), file=sys.stdout if r.clean else sys.stderr)
    return 0 if r.clean else EXIT_DAMAGED


# -- predict --------------------------------------------------------------------------------------
def _predict_args(p):
    p.add_argument("spec", help="defocus spec TOML file, or a built-in spec name (e.g. paper)")
    p.add_argument("--out", help="folder for predict.json and predict.png (default: the console table only)")
    p.add_argument("--resolution", type=positive_int, help="image width in px (height keeps the aspect ratio)")
    p.add_argument("--spp", type=spp_value, help="samples per pixel the render would use (for the cost estimate)")
    p.add_argument("--textures", help="comma-separated texture names or image paths (default: the spec's)")
    p.add_argument("--step-mm", type=positive_float, help="distance step in mm")
    p.add_argument("--renderer", choices=["mitsuba", "reference"], help="the renderer whose model is predicted")
    p.add_argument("--no-cost", action="store_true", help="skip the calibration render (no time or disk estimate)")
    _set_arg(p)
    _overwrite_arg(p)


def _predict_run(args) -> int:
    from vtcsuite.experiments.predict import format_table as format_predict_table
    from vtcsuite.experiments.predict import predict_spec, write_prediction

    spec = spec_from_args(args)
    kind = kind_of_spec_data(spec.data, spec.source)
    if kind is not SPEC_KINDS["defocus"]:
        raise UsageError(f"{spec.source}: {kind.what}; `vtcsuite predict` reads defocus specs (one plane per texture)")
    if args.out:
        preflight(args.out, overwrite=args.overwrite, option="--out")
    doc = predict_spec(spec, cost=not args.no_cost)
    print(format_predict_table(doc))
    if args.out:
        with _writing(args, ("--out", args.out)):
            paths = write_prediction(doc, args.out)
        for path in paths:
            print(path)
    return 0


# -- export ---------------------------------------------------------------------------------------
def _export_args(p):
    from vtcsuite.export import EXPORT_FORMATS
    from vtcsuite.training import DEFAULT_SHARD_SAMPLES

    p.add_argument("dir", help="dataset folder (any kind); for --format shards also a folder of scene datasets "
                               "(a generate or study output)")
    p.add_argument("--out", required=True, help="export folder (created; must be empty unless --overwrite)")
    p.add_argument("--format", choices=(*EXPORT_FORMATS, "shards"), default="png",
                   help="png: 16-bit greyscale PNG per frame and channel, scaling in export.json; npz: exact float32; "
                        "shards: scene datasets as WebDataset tar shards for training (one sample per scene and "
                        "camera position: focal stack, depth, CoC, all-in-focus, camera), index in shards.json")
    p.add_argument("--shard-size", help=f"--format shards: samples per shard (default {DEFAULT_SHARD_SAMPLES}), or "
                                        "bytes per shard with a unit (500MB, 1GiB)")
    p.add_argument("--colour", action="store_true", help="--format shards: RGB focal stacks and all-in-focus "
                                                         "(S, H, W, 3) instead of luminance Y (every scene colour)")
    p.add_argument("--channels", help="comma-separated channel names (default: every channel the frames hold)")
    p.add_argument("--overwrite", action="store_true", help="write into a folder holding other files (an earlier "
                                                             "export is replaced; files the suite did not write are kept)")
    _trust_damaged_arg(p)


def _export_shards_run(args) -> int:
    from vtcsuite.training import DEFAULT_SHARD_SAMPLES, SHARD_INDEX, export_shards

    if args.channels is not None:
        raise UsageError(f"--channels {args.channels!r}: a shard sample holds a fixed set of arrays (see shards.json); "
                         "leave --channels out with --format shards")
    size = args.shard_size if args.shard_size is not None else str(DEFAULT_SHARD_SAMPLES)
    r = export_shards(args.dir, args.out, shard_size=size, colour=args.colour, overwrite=args.overwrite,
                      trust_damaged=args.trust_damaged)  # every check (the size first) before any write
    print(f"{r['out']}: {r['n_samples']} samples of {len(r['sources'])} scene dataset(s) in {r['n_shards']} shard(s)")
    print(Path(r["out"]) / SHARD_INDEX)
    return 0


def _export_run(args) -> int:
    from vtcsuite.export import export_dataset

    if args.format == "shards":
        return _export_shards_run(args)
    for flag, given in (("--shard-size", args.shard_size is not None), ("--colour", args.colour)):
        if given:
            raise UsageError(f"{flag} applies to --format shards only (this is --format {args.format})")
    if not (Path(args.dir) / "manifest.json").is_file():
        from vtcsuite.training import GENERATE_INDEX

        if (Path(args.dir) / GENERATE_INDEX).is_file():
            raise UsageError(f"dir {str(args.dir)!r}: a set of scenes (its {GENERATE_INDEX}), not one dataset: "
                             f"--format shards exports a whole set (--format {args.format} one dataset at a time: "
                             "give a scene folder of it)")
        raise UsageError(f"dir {str(args.dir)!r}: no manifest.json (not a dataset folder)")
    channels = None
    if args.channels is not None:
        channels = [c.strip() for c in args.channels.split(",") if c.strip()]
        if not channels:
            raise UsageError(f"--channels {args.channels!r} names no channel")
    r = export_dataset(args.dir, args.out, fmt=args.format, channels=channels, overwrite=args.overwrite,
                       trust_damaged=args.trust_damaged)
    print(f"{r['out']}: {r['n_frames']} frames, channels {', '.join(r['channels'])} as {r['export_format']} "
          f"({r['files']} files)")
    print(Path(r["out"]) / "export.json")
    return 0


# -- analyze / report -----------------------------------------------------------------------------
def _trust_damaged_arg(p):
    from vtcsuite.datasets import TRUST_DAMAGED_HELP

    p.add_argument("--trust-damaged", action="store_true", help=TRUST_DAMAGED_HELP)


def _method(s: str) -> str:
    """A cue estimator: a registered name (checked here), or a ``MODULE:FUNCTION`` / ``FILE.py:FUNCTION``
    reference (imported and checked when the command runs, so a broken plug-in is a one-line error)."""
    from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS

    if ":" not in s and s not in DERIVATIVE_METHODS:
        raise argparse.ArgumentTypeError(f"unknown cue estimator {s!r}; choose one of "
                                         f"{', '.join(DERIVATIVE_METHODS.names())}, or give MODULE:FUNCTION")
    return s


def _measure_list(s: str) -> list:
    """``--measure``: comma-separated focus measures (names, ``MODULE:FUNCTION`` or ``FILE.py:FUNCTION``)."""
    from vtcsuite.analysis.focus import FOCUS_MEASURES

    items = [x.strip() for x in s.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"names no focus measure: {s!r}")
    for x in items:
        if ":" not in x and x not in FOCUS_MEASURES and x != "all":
            raise argparse.ArgumentTypeError(f"unknown focus measure {x!r}; choose one of "
                                             f"{', '.join(FOCUS_MEASURES.names())}, all, or give MODULE:FUNCTION")
    return items


def _measures_arg(p, default_help: str) -> None:
    p.add_argument("--measure", dest="measures", action="append", type=_measure_list, default=None,
                   metavar="M[,M...]", help="focus measures ranked beside the IQM through the same path (debiasing, "
                   "metrics, exponent): names, all (every registered one), MODULE:FUNCTION or FILE.py:FUNCTION; "
                   "repeatable. " + default_help)


def _chosen_measures(args):
    """The ``--measure`` values flattened (``all``: every registered measure), or None when not given."""
    from vtcsuite.analysis.focus import FOCUS_MEASURES

    if not getattr(args, "measures", None):
        return None
    flat = [m for group in args.measures for m in group]
    if "all" in flat:
        flat = [*FOCUS_MEASURES.names(), *(m for m in flat if m != "all" and m not in FOCUS_MEASURES.names())]
    return list(dict.fromkeys(flat))


def _analyze_args(p):
    p.add_argument("dir", help="dataset folder (written by `vtcsuite render`)")
    p.add_argument("--method", type=_method, default="causal_poly",
                   help="derivative estimator for the cues (default: the paper's)")
    p.add_argument("--alt-method", type=_method, default="local_poly",
                   help="second estimator reported alongside (default: centred local polynomial in time, any time steps)")
    p.add_argument("--iqm-source", default="auto", choices=["auto", "raw", "debiased"],
                   help="IQM series: debiased (two half-budget images) when the frames have them")
    _measures_arg(p, "Default: the IQM only.")
    _trust_damaged_arg(p)


def _analyze_scene(args) -> int:
    """The window analysis of a scene dataset: one line per window and slice, ``DIR/analysis.json``."""
    from vtcsuite.analysis.scene_pipeline import analyze_scene_dataset
    from vtcsuite.datasets import analysis_output

    a = analyze_scene_dataset(args.dir, method=args.method, iqm_source=args.iqm_source,
                              trust_damaged=args.trust_damaged)
    with analysis_output(args.dir):
        write_json_atomic(Path(args.dir) / "analysis.json", to_jsonable(a))
    print(f"{a['spec_name']} ({a['scene_type']}): {a['note']}")
    for sl in a["slices"]:
        for row in sl["rows"]:
            med = row.get("vtc_ratio_median")
            print(f"  focus {sl['focus_distance_mm']:g} mm, window {row['window']:>5}: median VTC ratio "
                  f"{'n/a' if med is None else f'{med:.3f}'} over {row['n_frames']} frames")
    print(f"{args.dir}/analysis.json")
    return 0


def _analyze_run(args) -> int:
    from vtcsuite.analysis.pipeline import analyze_dataset
    from vtcsuite.datasets import read_manifest

    m = read_manifest(args.dir)
    kind = dataset_kind_of(m, f"{args.dir}/manifest.json") if m is not None else SPEC_KINDS["defocus"]
    if kind.analyser == SPEC_KINDS["scene"].analyser:
        return _analyze_scene(args)
    if kind.analyser != SPEC_KINDS["defocus"].analyser:
        raise wrong_dataset_kind(repr(args.dir), kind, (SPEC_KINDS["defocus"], SPEC_KINDS["scene"]))
    a = analyze_dataset(args.dir, method=args.method, alt_method=args.alt_method, iqm_source=args.iqm_source,
                        measures=_chosen_measures(args), progress=lambda t: print(f"analysing {t}", file=sys.stderr),
                        trust_damaged=args.trust_damaged)
    for tex, e in a["textures"].items():
        m = e["metrics"]
        med = m["vtc_ratio_median_abs_err"]
        print(f"{tex:>14}: median |VTC ratio - 1| = {'n/a' if med is None else f'{med:.3f}'}, valid range "
              f"{m['vtc_valid_range_mm']}, TVTC sign agreement {m['tvtc_sign_agreement']}"
              + (f", {e['n_unconverged']} frame(s) not converged (render.spp = 'auto')" if e.get("n_unconverged") else "")
              + (f" (n/a: {m['na_reason']})" if m.get("na_reason") else ""))
    if a.get("measures"):
        print(format_ranking(a))
    print(f"{args.dir}/analysis.json")
    return 0


def format_ranking(a: dict) -> str:
    """The console table of an analysis' focus measures: one row per measure (best first), the median over
    textures of the median |ratio - 1| as defined (M'/M) and per gain exponent (M'/(n M)), the exponent."""
    r = a["measures"]
    order = r["as_defined"]["ranking"] + [m for m in r["summary"] if m not in r["as_defined"]["ranking"]]
    f = lambda v, p=True: "n/a" if v is None else (f"{100 * v:.1f} %" if p else f"{v:.3f}")  # noqa: E731
    w = max([len("measure"), *(len(m) for m in order)])
    lines = [f"{'measure':<{w}} {'gain n':>6} {'median |ratio-1|':>17} {'per gain':>9} {'exponent s':>10}  from"]
    for m in order:
        s, info = r["summary"][m], r["measures"][m]
        n = info.get("gain_exponent")
        e = s["exponent_median"]
        lines.append(f"{m:<{w}} {n if isinstance(n, int) else f'{n:.2f}':>6} {f(s['abs_err_median']):>17} "
                     f"{f(s['abs_err_median_per_gain']):>9} {f(None if e is None else -e, False):>10}  {info['origin']}")
    best = r["as_defined"]["best"]
    lines.append(f"best: {best} (median over textures of the median |ratio - 1|, {a['config']['method']} estimator)"
                 if best else "best: none (no measure has a finite ratio over the evaluation range)")
    return "\n".join(lines)


def _report_args(p):
    p.add_argument("dir", help="analysed dataset folder")
    p.add_argument("--out", required=True, help="report folder")
    p.add_argument("--reference", help="analysed reference-renderer dataset of the same frames (error budget)")
    p.add_argument("--allow-stale-reference", action="store_true", help="compare against a reference dataset made by "
                   "an older reference-renderer method (see `vtcsuite verify`)")
    _measures_arg(p, "Default: the measures the analysis ranked, else every registered one.")
    p.add_argument("--method", type=_method, default=None, help="cue estimator of the focus-measure section (default: "
                                                                "the analysis' own)")
    _trust_damaged_arg(p)
    _overwrite_arg(p)


def _report_run(args) -> int:
    from vtcsuite.datasets import read_manifest
    from vtcsuite.experiments.dataset_sections import prepare_report

    for option, folder in (("dir", args.dir), ("--reference", args.reference)):
        if folder is None:
            continue
        m = read_manifest(folder)
        if m is None:
            raise UsageError(f"{option} {str(folder)!r}: no manifest.json (not a dataset folder)")
        kind = dataset_kind_of(m, f"{folder}/manifest.json")
        if kind is not SPEC_KINDS["defocus"]:
            raise wrong_dataset_kind(f"{option} {str(folder)!r}", kind, (SPEC_KINDS["defocus"],))
    # every check that can refuse, and every section (a broken plug-in), before the report folder is created
    prepared = prepare_report(args.dir, reference_dir=args.reference, measures=_chosen_measures(args),
                              method=args.method, trust_damaged=args.trust_damaged,
                              allow_stale_reference=args.allow_stale_reference, reference_label="--reference",
                              stale_hint="pass --allow-stale-reference to compare against it anyway")
    with _writing(args, ("--out", args.out), inputs=(("dir", args.dir), ("--reference", args.reference))):
        out = prepared.write(args.out)
    print(Path(out) / "summary.md")
    return 0


# -- theory, renderer validation ------------------------------------------------------------------
def _theory_args(p):
    p.add_argument("--out", default="reports/theory", help="output folder (default: reports/theory)")
    _overwrite_arg(p)


def _theory_run(args) -> int:
    from vtcsuite.experiments.theory_report import write_theory_report

    with _writing(args, ("--out", args.out), reports=(args.out,)):
        paths = write_theory_report(args.out)
    for path in paths:
        print(path)
    return 0


def _validate_args(p):
    p.add_argument("--out", default="reports/renderer", help="report folder (default: reports/renderer)")
    p.add_argument("--quick", action="store_true", help="128 px and fewer samples (a few seconds)")
    _overwrite_arg(p)


def _validate_run(args) -> int:
    from vtcsuite.experiments.renderer_validation import write_renderer_report

    with _writing(args, ("--out", args.out), reports=(args.out,)):
        print(write_renderer_report(args.out, quick=args.quick))
    return 0


# -- time to collision ----------------------------------------------------------------------------
def _ttc_args(p):
    p.add_argument("spec_or_dir", help="a sequence spec (kind = 'sequence') to render, or a sequence dataset folder")
    p.add_argument("--out", required=True, help="dataset folder (for a spec) and where ttc.json goes")
    p.add_argument("--levels", type=pyramid_levels, default=None, help="pyramid levels, 1-6 (default: the spec's)")
    _set_arg(p)
    _trust_damaged_arg(p)
    _overwrite_arg(p)


def _ttc_run(args) -> int:
    from vtcsuite.analysis.ttc_pipeline import METHODS as TTC_METHODS
    from vtcsuite.analysis.ttc_pipeline import analyze_sequence
    from vtcsuite.datasets import analysis_output
    from vtcsuite.render.sequence import render_sequence
    from vtcsuite.scenes.sequence import load_sequence_spec

    src, out = Path(args.spec_or_dir), Path(args.out)
    if src.is_dir():
        if args.set_values:
            raise UsageError(f"--set applies to a spec; {str(src)!r} is a dataset folder (its spec is recorded)")
        data = src
        with _writing(args, ("--out", out), inputs=(("spec_or_dir", src),)):
            r = analyze_sequence(data, levels=args.levels, trust_damaged=args.trust_damaged)
            _write_ttc(out, data, r)
    else:
        spec = _with_set(args, load_sequence_spec(args.spec_or_dir))
        _check_output_folder("--out", out)
        render_sequence(spec, out, overwrite=args.overwrite)
        data = out
        r = analyze_sequence(data, levels=args.levels, trust_damaged=args.trust_damaged)
        with analysis_output(out):
            _write_ttc(out, data, r)
    for m in TTC_METHODS:
        v = r["metrics"][m]
        med = "n/a" if v["median_rel_err"] is None else f"{100 * v['median_rel_err']:.1f} %"
        print(f"{m:>14}: median rel err {med}, settled after {v['settled_after_frames']} pairs")
    print(out / "ttc.json")
    return 0


def _write_ttc(out: Path, data: Path, r: dict) -> None:
    doc = {"dataset": str(data), "t_mid_s": r["t_mid_s"], "ttc_true_centre_s": r["ttc_true_centre_s"],
           "ttc_centre_s": dict(r["ttc_centre_s"]), "metrics": r["metrics"]}
    write_json_atomic(out / "ttc.json", to_jsonable(doc))


def _ttc_report_args(p):
    p.add_argument("--out", default="reports/ttc", help="report folder (default: reports/ttc)")
    p.add_argument("--data", default="out/ttc", help="where the sequence datasets are rendered (resumable)")
    _overwrite_arg(p)


def _ttc_report_run(args) -> int:
    from vtcsuite.experiments.ttc_report import write_ttc_report

    with _writing(args, ("--out", args.out), ("--data", args.data), reports=(args.out,)):
        out, _ = write_ttc_report(args.out, data_dir=args.data, progress=True)
    print(Path(out) / "summary.md")
    return 0


def _dfd_report_args(p):
    p.add_argument("--out", default="reports/datasets", help="report folder (default: reports/datasets); the example "
                                                             "datasets go to OUT/examples")
    p.add_argument("--data", default="out/dfd-report", help="where the slanted-plane study renders (resumable)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _overwrite_arg(p)


def _dfd_report_run(args) -> int:
    from vtcsuite.experiments.dfd_report import write_dfd_report

    with _writing(args, ("--out", args.out), ("--data", args.data), reports=(args.out,)):
        print(write_dfd_report(args.out, work_dir=args.data, progress=not args.quiet))
    return 0


# -- stereo range noise and obstacle detection (seed 001, first part) ------------------------------
def _realisations(s: str) -> int:
    from vtcsuite.scenes.stereo_spec import MIN_REALISATIONS

    try:
        v = int(s)
    except ValueError:
        v = None
    if v is None or v < MIN_REALISATIONS:
        raise argparse.ArgumentTypeError(
            f"must be an integer >= {MIN_REALISATIONS}, got {s!r}: the modal per-pixel sample std of disparity needs "
            f"{MIN_REALISATIONS} realisations (the sample std of 2 draws is half-normal, its mode 0 whatever the noise)")
    return v


def _stereo_args(p):
    from vtcsuite.experiments.stereo_study import MATCHER_CHOICES

    p.add_argument("spec", help="stereo spec TOML (kind = 'stereo'), or a built-in one (e.g. stereo_gravel)")
    p.add_argument("--out", required=True, help="results folder: results.json and the figures; the dataset goes to "
                                                "OUT/dataset (resumed when it holds this spec's realisations)")
    p.add_argument("--realisations", type=_realisations, help="stereo pairs (default: the spec's "
                                                                         "render.realisations; at least 3)")
    _set_arg(p)
    p.add_argument("--matcher", choices=MATCHER_CHOICES, default=None,
                   help="disparity estimator (default: sgbm and ssd; all: every one)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _overwrite_arg(p)


def _stereo_run(args) -> int:
    from vtcsuite.experiments.stereo_study import MATCHER_CHOICES, run_stereo
    from vtcsuite.scenes.stereo_spec import load_stereo_spec

    spec = _with_set(args, load_stereo_spec(args.spec), {"render.realisations": args.realisations})
    matchers = {None: ("sgbm", "ssd"), "all": tuple(c for c in MATCHER_CHOICES if c != "all")}.get(
        args.matcher, (args.matcher,))
    with _writing(args, ("--out", args.out)):
        r = run_stereo(spec, args.out, matchers=matchers, progress=not args.quiet,
                       made_by=f"vtcsuite stereo {args.spec} --out {args.out}")
    for lv in r["levels"]:
        for m, x in lv["matchers"].items():
            fa = x["false_alarms"]["rate"]
            det = ", ".join(f"{o['height_mm']:.0f} mm at {o['distance_mm'] / 1000:g} m: {o['detected']['k']}/"
                            f"{o['detected']['n']}" for o in x["obstacles"])
            mode = x["disparity"]["sigma_d_mode_px"]
            print(f"{lv['rows_px']} x {lv['cols_px']} {m}: modal sigma_d {'n/a' if mode is None else f'{mode:.4f}'} px, "
                  f"false alarms {fa['k']}/{fa['n']} windows; detected {det}")
    print(Path(args.out) / "results.json")
    return 0


def _stereo_report_args(p):
    p.add_argument("--out", default="reports/stereo", help="report folder (default: reports/stereo)")
    p.add_argument("--data", default="out/stereo-report", help="where the realisations are rendered (resumable)")
    p.add_argument("--full", action="store_true", help="more realisations (see vtcsuite.experiments.stereo_report.PROFILES)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _overwrite_arg(p)


def _stereo_report_run(args) -> int:
    from vtcsuite.experiments.stereo_report import write_stereo_report

    with _writing(args, ("--out", args.out), ("--data", args.data), reports=(args.out,)):
        print(write_stereo_report(args.out, quick=not args.full, data_dir=args.data, progress=not args.quiet))
    return 0


# -- study ---------------------------------------------------------------------------------------
def _study_args(p):
    p.add_argument("spec", help="study TOML file (base spec + [grid]), or a built-in one (e.g. study_small)")
    p.add_argument("--out", required=True, help="study folder: datasets/<point>/, validity map, README.md "
                                                "(resumed when it holds this study's datasets)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=positive_int, help="worker processes of the local Dask cluster (default: one "
                                                        "per core, one thread each)")
    g.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port) to run the frames on")
    p.add_argument("--no-analysis", action="store_true", help="render only (no analysis, no validity map)")
    p.add_argument("--method", type=_method, default=None, help="cue estimator of every point's analysis "
                                                                "(a name or MODULE:FUNCTION; default causal_poly). "
                                                                "Refused for a study of scene specs, which is not "
                                                                "analysed")
    _measures_arg(p, "Default: the IQM only.")
    p.add_argument("--overwrite", action="store_true", help="replace datasets made from different specs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _study_run(args) -> int:
    from vtcsuite.experiments.study import run_study
    from vtcsuite.scenes.study import load_study

    plan = load_study(args.spec)
    measures = _chosen_measures(args)
    if plan.is_scene and (args.method is not None or measures):
        given = " and ".join(o for o, v in (("--method", args.method), ("--measure", measures)) if v)
        raise UsageError(f"{given} choose how a defocus study's points are analysed; {args.spec!r} is a study of scene "
                         "specs, whose points are rendered and not analysed (leave the option out; `vtcsuite analyze "
                         "DATASET` analyses one point by its windows)")
    doc = run_study(plan, args.out, workers=args.workers, scheduler=args.scheduler, overwrite=args.overwrite,
                    progress=not args.quiet, analysis=False if args.no_analysis else None,
                    measures=measures, method=args.method or "causal_poly")
    t = doc["timing"]
    print(f"{args.out}: {len(doc['points'])} datasets, {t['frames_rendered']} frames rendered, "
          f"{t['frames_kept']} kept, {t['total_frames']} in all ({t['render_s']:.1f} s on {t['workers']} worker(s), {t['scheduler']})")
    print(doc.get("readme") or Path(args.out) / "study.json")
    return 0


# -- generate (a random set of scene datasets) -----------------------------------------------------
def _generate_args(p):
    p.add_argument("spec", help="scene-set TOML file (kind = 'scene_set': a scene spec whose values may be "
                                "distributions), or a built-in one (e.g. dfd_random)")
    p.add_argument("--n", type=positive_int, required=True, help="number of scenes in the set (indexes 0 to N-1)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the set's seed: scene i's seed is a hash of it and "
                                                                   "i (default 0)")
    p.add_argument("--out", required=True, help="set folder: scene-<index:05d>/ datasets and generate.json (resumed "
                                                "when it holds this set and seed)")
    p.add_argument("--scenes", help="render only these scenes: 17, 10:20 (10 to 19), 10:, or a comma list")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=positive_int, help="worker processes of the local Dask cluster (default: one "
                                                        "per core, one thread each)")
    g.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port) to run the frames on")
    p.add_argument("--dry-run", action="store_true", help="draw the scenes, print the drawn ranges and the estimated "
                                                          "time and disk (a short calibration); write nothing")
    p.add_argument("--overwrite", action="store_true", help="replace scenes drawn from another set or seed (a user's "
                                                            "files are kept)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _generate_run(args) -> int:
    from vtcsuite.experiments import generate as generate_set
    from vtcsuite.scenes.distribution import load_scene_set

    sset = load_scene_set(args.spec)
    scenes = generate_set.parse_selection(args.scenes, args.n) if args.scenes else None
    if args.dry_run:
        generate_set.check_set_out(args.out)  # the run's check of its --out
        if args.scheduler:
            print(f"note: --dry-run estimates a run on this machine's workers; the cluster at {args.scheduler} is "
                  "not contacted nor timed", file=sys.stderr, flush=True)
        print(generate_set.format_dry_run(generate_set.dry_run(sset, n=args.n, seed=args.seed, scenes=scenes,
                                                               workers=args.workers)))
        return 0
    doc = generate_set.generate(sset, args.out, n=args.n, seed=args.seed, scenes=scenes, workers=args.workers,
                                scheduler=args.scheduler, overwrite=args.overwrite, progress=not args.quiet)
    r = doc["run"]
    print(f"{args.out}: {r['scenes']} scene(s), {r['rendered']} frames rendered, {r['kept']} kept, {r['total']} in all "
          f"({r['seconds']:.1f} s, " + (f"{r['frames_per_s']:.2f} frames/s " if r["frames_per_s"] else "")
          + f"on {r['workers']} worker(s), {r['scheduler']})")
    print(Path(args.out) / generate_set.INDEX)
    return 0


# -- navigation (closed loop) ----------------------------------------------------------------------
def _navigate_args(p):
    from vtcsuite.experiments.navigation import CONTROLLERS as NAV_CONTROLLERS

    p.add_argument("world", help="world spec TOML file (kind = 'world'), or a built-in world (e.g. world_obstacle)")
    p.add_argument("--out", required=True, help="output folder: run.json + path.csv (with --controller all, one "
                                                "subfolder per controller)")
    p.add_argument("--controller", choices=(*NAV_CONTROLLERS, "all"), default="all",
                   help="vtc (measured IQM), oracle (true cues), ttc (2/div baseline) or all (default)")
    _set_arg(p)
    p.add_argument("--steps", type=positive_int, default=None, help="control steps (default: the spec's control.steps)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _overwrite_arg(p)


def _navigate_run(args) -> int:
    from vtcsuite.experiments.navigation import CONTROLLERS as NAV_CONTROLLERS
    from vtcsuite.experiments.navigation import run_world, write_run
    from vtcsuite.scenes.world import load_world_spec

    world = _with_set(args, load_world_spec(args.world), {"control.steps": args.steps})
    controllers = NAV_CONTROLLERS if args.controller == "all" else (args.controller,)
    with _writing(args, ("--out", args.out)):
        for c in controllers:
            run = run_world(world, c, progress=not args.quiet)
            folder = Path(args.out) / c if len(controllers) > 1 else Path(args.out)
            write_run(run, folder)
            _print_run(c, run, folder)
    return 0


def _print_run(c, run, folder) -> None:
    from vtcsuite.experiments.navigation import run_metrics

    m = run_metrics(run)
    hit = f"collision at step {m['collision_step']} ({m['collision_wall']})" if m["collision"] else "no collision"
    print(f"{c:>6}: {hit}, min clearance {m['min_clearance_mm']:.0f} mm (target {m['clearance_target_mm']:g} mm), "
          f"zone accuracy {100 * m['zone_accuracy']:.0f} %, {m['steps']} steps in {m['wall_time_s']:.1f} s")
    print(folder / "run.json")


def _navigation_report_args(p):
    p.add_argument("--out", default="reports/navigation", help="report folder (default: reports/navigation)")
    p.add_argument("--data", default="out/navigation", help="where the runs go (run.json + path.csv per world and "
                                                            "controller)")
    p.add_argument("--full", action="store_true", help="four times the samples per pixel (default: the quick profile, "
                                                       "the worlds as written)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _overwrite_arg(p)


def _navigation_report_run(args) -> int:
    from vtcsuite.experiments.navigation_report import write_navigation_report

    with _writing(args, ("--out", args.out), ("--data", args.data), reports=(args.out,)):
        print(write_navigation_report(args.out, quick=not args.full, data_dir=args.data, progress=not args.quiet))
    return 0


# -- regression -----------------------------------------------------------------------------------
def _regression_args(p):
    from vtcsuite.experiments import regression

    p.add_argument("--spec", help="your defocus spec (TOML or built-in name); with --baseline PATH. Without --spec "
                                  "and --baseline: the packaged configuration against the packaged baseline")
    p.add_argument("--baseline", help="baseline file (JSON): checked against, or written with --write-baseline. "
                                      "Alone it re-runs the spec the baseline records")
    p.add_argument("--write-baseline", action="store_true", help="make the baseline (with --spec: at --baseline PATH; "
                   "alone: the packaged vtcsuite/data/cue_regression.json, from a source checkout only)")
    p.add_argument("--seeds", type=_int_at_least(3, "integer >= 3, a"), default=len(regression.DEFAULT_SEEDS),
                   help="Mitsuba seeds whose spread sets the tolerances (default: %(default)s; the reference renderer "
                        "needs one run)")
    _measures_arg(p, "Default: the IQM only.")
    p.add_argument("--method", dest="methods", action="append", type=_method, default=None,
                   help="cue estimator(s) whose metrics are kept (repeatable; default: causal_poly and local_poly)")
    p.add_argument("--renderer", choices=["mitsuba", "reference"], help="override the spec's renderer")
    _set_arg(p)
    p.add_argument("--overwrite", action="store_true", help="allow replacing an existing baseline")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _regression_run(args) -> int:
    """Exit 0 when every metric is within its tolerance, 1 when one is not (a regression, like a failing test),
    2 for bad input."""
    from vtcsuite.experiments import regression

    t0 = time.perf_counter()
    if args.spec is None and args.baseline is None:
        if args.set_values or args.measures or args.methods or args.renderer:
            raise UsageError("--set, --measure, --method and --renderer apply to --spec S --baseline PATH; the packaged "
                             "configuration is fixed")
        if args.write_baseline:
            print(regression.write_baseline(overwrite=args.overwrite))
            return 0
        bad = regression.run_all()
        for line in bad:
            print(f"REGRESSION {line}")
        print(f"regression: {'FAIL' if bad else 'ok'} (packaged configuration, {time.perf_counter() - t0:.0f} s)")
        return 1 if bad else 0
    if args.baseline is None:
        raise UsageError("--spec needs --baseline PATH (the file to check against, or to write with --write-baseline)")
    progress = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    if args.write_baseline:
        if args.spec is None:
            raise UsageError("--write-baseline --baseline PATH needs --spec S (the spec the baseline is made for)")
        spec = spec_from_args(args)
        if Path(args.baseline).exists() and not args.overwrite:
            raise UsageError(f"--baseline {args.baseline!r} exists; pass --overwrite to replace it on purpose")
        _check_output_folder("--baseline", Path(args.baseline).parent)
        doc = regression.make_spec_baseline(spec, seeds=range(1, args.seeds + 1), measures=_chosen_measures(args) or (),
                                            methods=args.methods or ("causal_poly", "local_poly"), progress=progress)
        path = regression.write_spec_baseline(doc, args.baseline, overwrite=args.overwrite)
        print(f"{path}: {len(doc['metrics'])} metrics of {spec.source}; {doc['tolerance_rule']} "
              f"({doc['runtime_s']:.0f} s)")
        return 0
    base = regression.load_spec_baseline(args.baseline)
    if args.measures or args.methods or args.renderer or args.set_values:
        raise UsageError("--measure, --method, --renderer and --set are recorded in the baseline; to change them make "
                         "a new baseline with --write-baseline")
    spec = spec_from_args(args) if args.spec else None
    r = regression.check_spec_baseline(base, spec)
    print(r.message())
    print(f"regression: {'FAIL' if not r.ok else 'ok'} ({r.checked} metrics, {r.seconds:.0f} s to render and analyse; "
          f"baseline {args.baseline})")
    return 0 if r.ok else 1



# -- the landing page of a folder of reports -----------------------------------------------------
def _reports_index_args(p):
    p.add_argument("dir", nargs="?", default="reports", help="the folder holding the report folders (default: reports)")
    _overwrite_arg(p)


def _reports_index_run(args) -> int:
    from vtcsuite.experiments.reports import write_landing_page

    if not Path(args.dir).is_dir():
        raise UsageError(f"reports-index: {args.dir!r} is not a folder")
    print(write_landing_page(args.dir, overwrite=args.overwrite))
    return 0


#: Every subcommand, in the order ``--help`` lists them (the main job first).
COMMANDS: Dict[str, Command] = {
    "reproduce": Command("render, analyse and report the paper's experiment (the main job)", _reproduce_args,
                         _reproduce_run),
    "render": Command("render a spec into a dataset (EXR frames + manifest)", _render_args, _render_run),
    "verify": Command("check every frame of a dataset against its manifest", _verify_args, _verify_run),
    "predict": Command("before rendering: per texture, the evaluable frames, the predicted exponent and ratio, a verdict "
                       "and the render cost", _predict_args, _predict_run),
    "export": Command("a dataset as 16-bit PNG or npz + frames.csv for users without EXR, or scene datasets as "
                      "training shards (--format shards)", _export_args, _export_run),
    "analyze": Command("IQM series, measured and theoretical VTC/TVTC and metrics of a dataset", _analyze_args,
                       _analyze_run),
    "report": Command("figures, tables and metrics.json of an analysed dataset", _report_args, _report_run),
    "theory": Command("write the theory figures (Figs. 1, 3, 4) and the Appendix C study", _theory_args, _theory_run),
    "ttc": Command("render (from a sequence spec) and analyse a time-to-collision sequence", _ttc_args, _ttc_run),
    "ttc-report": Command("the three TTC experiments and the multiresolution study (reports/ttc)", _ttc_report_args,
                          _ttc_report_run),
    "dfd-report": Command("example defocus datasets and the slanted-plane window study (reports/datasets)",
                          _dfd_report_args, _dfd_report_run),
    "stereo": Command("render a stereo spec's realisations, estimate disparity, measure range noise and obstacle "
                      "detection against the model", _stereo_args, _stereo_run),
    "stereo-report": Command("the stereo range-noise and obstacle-detection study of seed 001 (reports/stereo)",
                             _stereo_report_args, _stereo_report_run),
    "study": Command("render a study (base spec x grid) as Dask tasks, analyse it, and map where the cue holds",
                     _study_args, _study_run),
    "generate": Command("render N random scene datasets drawn from a scene set (distributions of scenes) on one "
                        "Dask pool", _generate_args, _generate_run),
    "regression": Command("compare cue metrics of a small fixed configuration with the packaged baseline",
                          _regression_args, _regression_run),
    "validate-renderer": Command("knife-edge, geometry and IQM-bias validation of the Mitsuba renderer",
                                 _validate_args, _validate_run),
    "navigate": Command("drive an observer through a world closed loop (VTC, oracle, TTC controllers)",
                        _navigate_args, _navigate_run),
    "navigation-report": Command("every built-in world with the three controllers (reports/navigation)",
                                 _navigation_report_args, _navigation_report_run),
    "reports-index": Command("the landing page of a folder of reports (reports/index.html): each report's headline, "
                             "summary figure and link; the report commands refresh it", _reports_index_args,
                             _reports_index_run),
}


def _overwrite_arg(p) -> None:
    p.add_argument("--overwrite", action="store_true", help="write into a folder that holds files the suite did not "
                                                             "write (they are kept; only the suite's own are replaced)")


@contextlib.contextmanager
def _writing(args, *folders, inputs=(), reports=()):
    """Open the command's output folders (``(option, path)`` pairs) for the body: each checked before any
    write (not a file, writable, not locked, not an input dataset nor inside or around one, no file the
    suite did not write unless ``--overwrite``), locked, and its inventory kept (:mod:`vtcsuite.outputs`).
    After the body, the landing page beside each of the ``reports`` folders is refreshed where the suite
    wrote one (:func:`vtcsuite.experiments.reports.refresh_landing_page`)."""
    from vtcsuite.experiments.reports import refresh_landing_page

    overwrite = bool(getattr(args, "overwrite", False))
    for option, path in folders:  # every check of every folder first: a refused second one leaves the first untouched
        preflight(path, overwrite=overwrite, inputs=inputs, option=option)
    with contextlib.ExitStack() as stack:
        for option, path in folders:
            stack.enter_context(output_folder(path, overwrite=overwrite, inputs=inputs, option=option))
        yield
    parents = []
    for path in reports:
        parent = Path(os.path.abspath(path)).parent
        if parent not in parents:
            parents.append(parent)
            refresh_landing_page(path)


def _check_output_folder(option: str, path) -> None:
    """Refuse an output folder that exists as a file, lies below a file or is not writable, before any work."""
    problem = output_folder_problem(path)
    if problem:
        raise UsageError(f"{option} {str(path)!r} {problem}")


def build_parser(argv=None) -> argparse.ArgumentParser:
    """The parser of every command; with ``argv`` (the command line to parse), the options of only the command it
    names. A command's options and its run import what they need when they are built or run (the profiles of
    ``reproduce``, the estimators of ``analyze``), so that a command starts without the modules of the others
    (``vtcsuite --help`` and ``vtcsuite render`` import no report, study or stereo code)."""
    chosen = None if argv is None else next((a for a in argv if not str(a).startswith("-")), "")
    parser = _Parser(prog="vtcsuite", description="vtcsuite: rendering validation of the VTC, TVTC "
                                     "and time-to-collision cues. `vtcsuite reproduce` runs the paper's experiment.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show full tracebacks")
        if chosen is None or name == chosen:
            cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def _os_error_message(exc: OSError) -> str:
    what = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        what = "no space left on the device"
    path = exc.filename if exc.filename is not None else None
    return f"{what}: {path!r}" if path is not None else what


def _one_line(message) -> str:
    """A message as one line: some decoders (imageio) append advice on further lines."""
    return "; ".join(line.strip() for line in str(message).splitlines() if line.strip())


def _warnings_shown_as_lines(default):
    """A ``warnings.showwarning`` that shows the suite's own warnings (``UserWarning`` raised in its modules) as one
    ``warning:`` line on stderr, as the command's other messages (a user read a source line of the CLI after
    one), and any other warning with ``default``."""

    def show(message, category, filename, lineno, file=None, line=None):
        homes = [Path(p).resolve() for name in ("vtcsuite", "vtcsuite.render", "vtcsuite.analysis", "vtcsuite.scenes")
                 if (m := sys.modules.get(name)) is not None for p in getattr(m, "__path__", [])]
        here = Path(filename).resolve()
        if issubclass(category, UserWarning) and any(here.is_relative_to(h) for h in homes):
            print(f"warning: {_one_line(message)}", file=file or sys.stderr, flush=True)
            return
        default(message, category, filename, lineno, file, line)

    return show


def _sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess in the tests
    # a SIGTERM sent to the whole process group (a batch system, `timeout`, `kill -- -PGID`) ends a local Dask
    # cluster's workers too, and its nannies, in this process, would log each as a worker to restart while the
    # job is stopping them: the job says in one line that it stopped
    import logging

    for name in ("distributed", "distributed.nanny"):
        _LEVELS_BEFORE_SIGTERM.setdefault(name, logging.getLogger(name).level)
        logging.getLogger(name).setLevel(logging.ERROR)
    raise SystemExit(143)


_LEVELS_BEFORE_SIGTERM: dict = {}  # restored when main() returns (an in-process caller's loggers as they were)


def main(argv=None) -> int:
    argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (argparse printed it, naming the option) or --help
        return int(exc.code or 0)
    debug = getattr(args, "debug", False)
    previous = signal.signal(signal.SIGTERM, _sigterm) if _is_main_thread() else None
    require_output_scope(True)  # every file a command writes lies in an output folder it opened
    shown = warnings.showwarning
    warnings.showwarning = _warnings_shown_as_lines(shown)
    try:
        return int(args._run(args) or 0)
    except (VtcsuiteError, ValueError) as exc:
        if debug:
            raise
        print(f"vtcsuite {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        if debug:
            raise
        print(f"vtcsuite {args.command}: error: {_one_line(_os_error_message(exc))}", file=sys.stderr)
        return 2
    except WorkerLostError as exc:
        if debug:
            raise
        print(f"vtcsuite {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_WORKER_LOST
    except KeyboardInterrupt:
        print(f"vtcsuite {args.command}: interrupted{_resume_hint(args)}", file=sys.stderr)
        return 130
    except SystemExit as exc:
        if exc.code == 143:
            print(f"vtcsuite {args.command}: terminated{_resume_hint(args)}", file=sys.stderr)
            return 143
        raise
    except Exception as exc:  # an internal fault, not the user's input
        if debug:
            raise
        print(f"vtcsuite {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} (run with --debug "
              "for the traceback)", file=sys.stderr)
        return 1
    finally:
        warnings.showwarning = shown
        require_output_scope(False)
        if _LEVELS_BEFORE_SIGTERM:
            import logging

            for name, level in _LEVELS_BEFORE_SIGTERM.items():
                logging.getLogger(name).setLevel(level)
            _LEVELS_BEFORE_SIGTERM.clear()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


#: Commands whose interrupted run the same command resumes (the frame-job engine's commits are kept).
RESUMABLE = ("reproduce", "render", "study", "generate")


def _resume_hint(args) -> str:
    if args.command not in RESUMABLE or getattr(args, "dry_run", False):  # a dry run commits nothing
        return ""
    return "; the frames committed so far are kept: the same command goes on from them"


def _is_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":  # pragma: no cover - use `python -m vtcsuite`
    sys.exit(main())

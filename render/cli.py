"""``vtcsuite render`` and ``vtcsuite verify``."""

from __future__ import annotations

import sys

from vtcsuite.cli import COMMANDS, UsageError


def _positive_int(name):
    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise UsageError(f"{name} must be a positive integer, got {s!r}") from None
        if v <= 0:
            raise UsageError(f"{name} must be a positive integer, got {s!r}")
        return v
    return parse


def _render_args(p):
    p.add_argument("spec", help="spec TOML file, or a built-in spec name (e.g. paper)")
    p.add_argument("--out", required=True, help="dataset folder (created; resumed if it holds this spec's dataset)")
    p.add_argument("--resolution", help="image width in px (height keeps the aspect ratio)")
    p.add_argument("--spp", help="samples per pixel (Mitsuba)")
    p.add_argument("--textures", help="comma-separated texture names or paths (default: the spec's)")
    p.add_argument("--step-mm", help="distance step in mm")
    p.add_argument("--renderer", choices=["mitsuba", "reference"])
    p.add_argument("--seed", help="sampler seed")
    p.add_argument("--overwrite", action="store_true", help="replace a dataset made from a different spec")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _float(name, s):
    try:
        v = float(s)
    except ValueError:
        raise UsageError(f"{name} must be a number, got {s!r}") from None
    if not v > 0:
        raise UsageError(f"{name} must be > 0, got {s!r}")
    return v


def spec_from_args(args):
    from vtcsuite.scenes.spec import load_spec

    spec = load_spec(args.spec)
    textures = None
    if args.textures:
        textures = [t.strip() for t in args.textures.split(",") if t.strip()]
    return spec.with_overrides(
        resolution=_positive_int("--resolution")(args.resolution) if args.resolution else None,
        spp=_positive_int("--spp")(args.spp) if args.spp else None,
        textures=textures,
        step_mm=_float("--step-mm", args.step_mm) if args.step_mm else None,
        renderer=args.renderer,
        seed=int(args.seed) if args.seed else None,
    )


def _render_run(args) -> int:
    from .job import render_dataset

    spec = spec_from_args(args)
    summary = render_dataset(spec, args.out, overwrite=args.overwrite, progress=not args.quiet)
    print(f"{summary['out']}: {summary['rendered']} frames rendered, {summary['skipped']} kept, "
          f"{summary['total']} in all ({summary['seconds']:.1f} s, renderer {spec.data['render']['renderer']}"
          f"{', variant ' + summary['variant'] if summary['variant'] else ''})")
    return 0


def _verify_args(p):
    p.add_argument("dir", help="dataset folder")


def _verify_run(args) -> int:
    from .dataset import open_dataset, read_manifest

    m = read_manifest(args.dir)
    if m is not None and m.get("kind") == "sequence":
        from .sequence import verify_sequence

        missing, corrupt = verify_sequence(args.dir)
        n = m["spec"]["motion"]["frames"]
    else:
        ds = open_dataset(args.dir)
        missing, corrupt = ds.verify()
        n = len(ds.spec.frame_ids())
    for rel in missing:
        print(f"missing  {rel}")
    for rel in corrupt:
        print(f"corrupt  {rel}")
    ok = n - len(missing) - len(corrupt)
    print(f"{args.dir}: {ok}/{n} frames complete and valid, {len(missing)} missing, {len(corrupt)} corrupt",
          file=sys.stderr if (missing or corrupt) else sys.stdout)
    return 1 if (missing or corrupt) else 0


COMMANDS["render"] = ("render a spec into a dataset (EXR frames + manifest)", _render_args, _render_run)
COMMANDS["verify"] = ("check every frame of a dataset against its manifest", _verify_args, _verify_run)


def _validate_args(p):
    p.add_argument("--out", default="reports/renderer", help="report folder (default: reports/renderer)")
    p.add_argument("--quick", action="store_true", help="128 px and fewer samples (a few seconds)")


def _validate_run(args) -> int:
    from .validation import write_renderer_report

    print(write_renderer_report(args.out, quick=args.quick))
    return 0


COMMANDS["validate-renderer"] = ("knife-edge, geometry and IQM-bias validation of the Mitsuba renderer",
                                 _validate_args, _validate_run)

"""The ``vtcsuite`` command line.

Subcommands are registered in :data:`COMMANDS` (name -> (help, add_arguments, run)). Errors that
come from bad input (:class:`UsageError`, ``ValueError`` raised by the spec loader, a missing
file) exit with status 2 and a one-line message; nothing else is printed as a traceback unless
``--debug`` is given.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Dict, Tuple

__all__ = ["COMMANDS", "UsageError", "main"]


class UsageError(Exception):
    """Bad input from the user: printed as ``vtcsuite: error: ...``, exit status 2."""


def _theory_args(p: argparse.ArgumentParser):
    p.add_argument("--out", default="reports/theory", help="output folder (default: reports/theory)")


def _theory_run(args) -> int:
    from vtcsuite.analysis.theory_report import write_theory_report

    paths = write_theory_report(args.out)
    for path in paths:
        print(path)
    return 0


def _analyze_args(p: argparse.ArgumentParser):
    p.add_argument("dir", help="dataset folder (written by `vtcsuite render`)")
    p.add_argument("--method", default="causal_poly", help="derivative estimator for the cues (default: the paper's)")
    p.add_argument("--alt-method", default="savgol", help="second estimator reported alongside")
    p.add_argument("--iqm-source", default="auto", choices=["auto", "raw", "debiased"],
                   help="IQM series: debiased (two half-budget images) when the frames have them")


def _analyze_run(args) -> int:
    from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS
    from vtcsuite.analysis.pipeline import analyze_dataset

    for name in (args.method, args.alt_method):
        if name not in DERIVATIVE_METHODS:
            raise UsageError(f"unknown derivative method {name!r}; choose one of {sorted(DERIVATIVE_METHODS)}")
    a = analyze_dataset(args.dir, method=args.method, alt_method=args.alt_method, iqm_source=args.iqm_source,
                        progress=lambda t: print(f"analysing {t}", file=sys.stderr))
    for tex, e in a["textures"].items():
        m = e["metrics"]
        med = m["vtc_ratio_median_abs_err"]
        print(f"{tex:>14}: median |VTC ratio - 1| = {med:.3f}, valid range {m['vtc_valid_range_mm']}, "
              f"TVTC sign agreement {m['tvtc_sign_agreement']}")
    print(f"{args.dir}/analysis.json")
    return 0


def _report_args(p: argparse.ArgumentParser):
    p.add_argument("dir", help="analysed dataset folder")
    p.add_argument("--out", required=True, help="report folder")
    p.add_argument("--reference", help="analysed reference-renderer dataset of the same frames (error budget)")


def _report_run(args) -> int:
    from vtcsuite.analysis.report import write_report

    out = write_report(args.dir, args.out, reference_dir=args.reference)
    print(out / "summary.md")
    return 0


def _reproduce_args(p: argparse.ArgumentParser):
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="the default: all textures, 192 px, 20 mm steps, 2 x 64 spp")
    g.add_argument("--full", action="store_true", help="paper scale: 256 px, 10 mm steps, 2 x 512 spp")
    p.add_argument("--out", default=None, help="work folder for datasets (default: out/reproduce-PROFILE)")
    p.add_argument("--report", default=None, help="report folder (default: reports/paper for --quick, "
                                                  "OUT/report for --full)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _reproduce_run(args) -> int:
    from vtcsuite.reproduce import reproduce

    profile = "full" if args.full else "quick"
    out = args.out or f"out/reproduce-{profile}"
    report = args.report or ("reports/paper" if profile == "quick" else f"{out}/report")
    path = reproduce(profile=profile, out=out, report_dir=report, progress=not args.quiet)
    print(path / "summary.md")
    return 0


def _regression_args(p: argparse.ArgumentParser):
    p.add_argument("--write-baseline", action="store_true", help="regenerate tests/baselines/cue_regression.json")
    p.add_argument("--overwrite", action="store_true", help="allow replacing an existing baseline")


def _regression_run(args) -> int:
    from vtcsuite import regression as rg

    if args.write_baseline:
        print(rg.write_baseline(overwrite=args.overwrite))
        return 0
    base = rg.load_baseline()
    bad = rg.compare(rg.run_config("reference"), base["reference"], reference=True)
    bad += rg.compare(rg.run_config("mitsuba", base["seed"]), base["mitsuba"], reference=False)
    bad += rg.compare(rg.run_ttc_config(base["seed"]), base["ttc"], reference=False, metrics_names=rg.TTC_METRICS)
    for line in bad:
        print(f"REGRESSION {line}")
    print("regression: " + ("FAIL" if bad else "ok"))
    return 1 if bad else 0


def _ttc_args(p: argparse.ArgumentParser):
    p.add_argument("spec_or_dir", help="a sequence spec (kind = 'sequence') to render, or a sequence dataset folder")
    p.add_argument("--out", required=True, help="dataset folder (for a spec) and where ttc.json goes")
    p.add_argument("--levels", type=int, default=None, help="pyramid levels (default: the spec's)")


def _ttc_run(args) -> int:
    import json as _json
    from pathlib import Path

    import numpy as np

    from vtcsuite.analysis.pipeline import _jsonable
    from vtcsuite.analysis.ttc_pipeline import METHODS, analyze_sequence
    from vtcsuite.render.sequence import render_sequence
    from vtcsuite.scenes.sequence import load_sequence_spec

    src = Path(args.spec_or_dir)
    out = Path(args.out)
    if src.is_dir():
        data = src
    else:
        render_sequence(load_sequence_spec(args.spec_or_dir), out)
        data = out
    r = analyze_sequence(data, levels=args.levels)
    out.mkdir(parents=True, exist_ok=True)
    doc = _jsonable({"dataset": str(data), "t_mid_s": r["t_mid_s"], "ttc_true_centre_s": r["ttc_true_centre_s"],
                     "ttc_centre_s": {m: np.asarray(r["ttc_centre_s"][m]) for m in METHODS}, "metrics": r["metrics"]})
    (out / "ttc.json").write_text(_json.dumps(doc, indent=1) + "\n")
    for m in METHODS:
        v = r["metrics"][m]
        med = "n/a" if v["median_rel_err"] is None else f"{100 * v['median_rel_err']:.1f} %"
        print(f"{m:>14}: median rel err {med}, settled after {v['settled_after_frames']} pairs")
    print(out / "ttc.json")
    return 0


def _ttc_report_args(p: argparse.ArgumentParser):
    p.add_argument("--out", default="reports/ttc", help="report folder (default: reports/ttc)")
    p.add_argument("--data", default="out/ttc", help="where the sequence datasets are rendered (resumable)")


def _ttc_report_run(args) -> int:
    from vtcsuite.analysis.ttc_report import write_ttc_report

    out, _ = write_ttc_report(args.out, data_dir=args.data, progress=True)
    print(out / "summary.md")
    return 0


COMMANDS: Dict[str, Tuple[str, Callable, Callable]] = {
    "ttc": ("render (from a sequence spec) and analyse a time-to-collision sequence", _ttc_args, _ttc_run),
    "ttc-report": ("the three TTC experiments and the multiresolution study (reports/ttc)", _ttc_report_args,
                   _ttc_report_run),
    "regression": ("compare cue metrics of a small fixed configuration with the committed baseline",
                   _regression_args, _regression_run),
    "theory": ("write the theory figures (Figs. 1, 3, 4) and the Appendix C study", _theory_args, _theory_run),
    "analyze": ("IQM series, measured and theoretical VTC/TVTC and metrics of a dataset", _analyze_args, _analyze_run),
    "report": ("figures, tables and metrics.json of an analysed dataset", _report_args, _report_run),
    "reproduce": ("render, analyse and report the paper's experiment (the main job)", _reproduce_args, _reproduce_run),
}


def _register_optional():
    """Subcommands living in other modules register themselves into COMMANDS on import."""
    from vtcsuite.render import cli as render_cli  # noqa: F401  (adds render, verify)


def build_parser() -> argparse.ArgumentParser:
    _register_optional()
    parser = argparse.ArgumentParser(prog="vtcsuite", description="vtcsuite: rendering validation of the VTC, TVTC "
                                     "and time-to-collision cues. `vtcsuite reproduce` runs the paper's experiment.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    order = ["reproduce", "render", "verify", "analyze", "report", "theory", "ttc", "ttc-report", "regression",
             "validate-renderer"]
    for name in sorted(COMMANDS, key=lambda n: order.index(n) if n in order else len(order)):
        help_, add_args, run = COMMANDS[name]
        p = sub.add_parser(name, help=help_, description=help_)
        add_args(p)
        p.set_defaults(_run=run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ValueError, FileNotFoundError, FileExistsError, IsADirectoryError) as exc:
        if args.debug:
            raise
        print(f"vtcsuite {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vtcsuite: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover - use `python -m vtcsuite` (one COMMANDS registry)
    from vtcsuite.cli import main as _main

    sys.exit(_main())

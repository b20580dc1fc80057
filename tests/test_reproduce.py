"""End to end: `vtcsuite reproduce` from an empty folder, through the command line.

- The smoke profile (3 textures, 128 px, 50 mm steps, no TTC; about a minute on 2 cores) runs in CI and
  compares every number of its metrics.json with the committed reference of that profile,
  ``tests/data/reproduce_smoke_metrics.json``. When a change moves a number on purpose, regenerate it
  with ``./vtc reproduce --smoke --out out/smoke --report out/smoke/report`` and copy the report's
  metrics.json there without its three path fields (``config.made_by``, ``config.dataset``,
  ``config.reference_dataset``), and say why in the commit.
- The quick profile regenerates the committed reports/paper/metrics.json: slow (about 9 minutes),
  deselected by `./vtc test`; run with `./vtc test -m slow`.
"""

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SMOKE_REFERENCE = REPO / "tests" / "data" / "reproduce_smoke_metrics.json"
#: the fields of metrics.json that name where the run was (not what it measured)
PATH_FIELDS = ("made_by", "dataset", "reference_dataset")


def _differences(new, old, where="", out=None):
    """Every place two JSON documents differ: a number beyond 1e-9 relative, any other value, a key."""
    out = [] if out is None else out
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            at = f"{where}.{k}" if where else str(k)
            if k not in new or k not in old:
                out.append(f"{at}: only in the {'reference' if k in old else 'new run'}")
            else:
                _differences(new[k], old[k], at, out)
    elif isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(new, old)):
            _differences(a, b, f"{where}[{i}]", out)
    elif isinstance(old, float) and isinstance(new, (int, float)) and not isinstance(new, bool):
        if new != pytest.approx(old, rel=1e-9, abs=1e-12):
            out.append(f"{where}: {new!r} != {old!r}")
    elif new != old:
        out.append(f"{where}: {new!r} != {old!r}")
    return out


@pytest.mark.mitsuba
def test_smoke_reproduction_from_an_empty_folder_matches_its_committed_reference(tmp_path, mitsuba_variant):
    """Every number of the smoke profile's metrics.json (verdicts, IQM bias, exponent intervals, predictor,
    focus measures, illumination, aperture, per-texture cues) against the committed reference: a change
    that moves any of them fails here, in CI, not only in the slow quick-profile check."""
    from vtcsuite.cli import main

    work, report = tmp_path / "work", tmp_path / "report"
    assert main(["reproduce", "--smoke", "--out", str(work), "--report", str(report), "--quiet"]) == 0
    new = json.loads((report / "metrics.json").read_text())
    old = json.loads(SMOKE_REFERENCE.read_text())
    for k in PATH_FIELDS:
        new["config"].pop(k)
    diffs = _differences(new, old)
    assert not diffs, f"{len(diffs)} difference(s) from {SMOKE_REFERENCE.name}, first: " + "; ".join(diffs[:8])
    # what a reader sees: the key results first, the summary figure embedded, no TTC folder of this profile
    md = (report / "summary.md").read_text()
    assert md.index("## Key results") < md.index("Made by") and "figures/summary.png" in md
    assert (report / "figures" / "summary.png").is_file() and not (report / "ttc").exists()
    card = json.loads((report / "report.json").read_text())
    assert card["name"] == "paper" and card["headline"]["verdict"].startswith("holds for ")
    run = json.loads((work / "run.json").read_text())
    assert run["ttc_report"] is None and run["defocus_frames_rendered"] > 0


def test_the_smoke_differences_helper_catches_a_moved_number():
    old = {"a": {"x": 0.5, "v": "holds", "r": [1.0, 2.0]}}
    assert _differences(old, old) == []
    assert _differences({"a": {"x": 0.5000001, "v": "holds", "r": [1.0, 2.0]}}, old) == ["a.x: 0.5000001 != 0.5"]
    assert _differences({"a": {"x": 0.5, "v": "fails", "r": [1.0, 2.0]}}, old) == ["a.v: 'fails' != 'holds'"]
    assert _differences({"a": {"x": 0.5, "v": "holds"}}, old) == ["a.r: only in the reference"]


@pytest.mark.slow
@pytest.mark.mitsuba
def test_quick_reproduction_matches_committed_report(tmp_path, mitsuba_variant):
    from vtcsuite.experiments.paper import reproduce

    out = reproduce(profile="quick", out=tmp_path / "work", report_dir=tmp_path / "report", progress=False)
    new = json.loads((out / "metrics.json").read_text())
    old = json.loads((REPO / "reports" / "paper" / "metrics.json").read_text())
    assert set(new["textures"]) == set(old["textures"])
    for tex, m in old["textures"].items():
        for k, v in m.items():
            if isinstance(v, float):
                assert new["textures"][tex][k] == pytest.approx(v, rel=1e-6, abs=1e-9), (tex, k)
            else:
                assert new["textures"][tex][k] == v, (tex, k)
    assert (out / "index.html").stat().st_size > 100_000
    assert (out / "ttc" / "metrics.json").is_file()

"""The committed defocus-dataset report (reports/datasets): its example datasets verify and are what
`vtcsuite dfd-report` makes from the built-in specs; the slow test regenerates it bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vtcsuite.datasets import open_scene, verify_dataset
from vtcsuite.experiments.dfd_report import EXAMPLES
from vtcsuite.scenes.scene import load_scene_spec

REPORT = Path(__file__).resolve().parents[1] / "reports" / "datasets"


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_committed_example_verifies_and_comes_from_the_builtin_spec(name):
    root = REPORT / "examples" / name
    r = verify_dataset(root)
    assert r.clean, r.lines()[:5]
    spec_name, overrides = EXAMPLES[name]
    want = load_scene_spec(spec_name)
    want = want.with_overrides(overrides) if overrides else want
    spec, frames, m = open_scene(root)
    assert m["spec_digest"] == want.digest  # the committed data is the built-in spec's, as the command renders it
    assert len(frames) == len(want.frame_ids())
    assert spec.width_px == 128 and spec.height_px == 128


def test_example_sizes_in_the_report_match_the_files():
    metrics = json.loads((REPORT / "metrics.json").read_text())
    for name in EXAMPLES:
        files = [p for p in (REPORT / "examples" / name).rglob("*") if p.is_file() and not p.name.startswith(".")]
        assert metrics["examples"][name]["bytes"] == sum(p.stat().st_size for p in files)
    assert sum(v["bytes"] for v in metrics["examples"].values()) < 6e6  # "a few MB at most"


@pytest.mark.slow
def test_dfd_report_regenerates_bit_for_bit(tmp_path):
    from vtcsuite.cli import main

    out = tmp_path / "datasets"
    assert main(["dfd-report", "--out", str(out), "--data", str(tmp_path / "work"), "--quiet"]) == 0
    for rel in ["README.md", "windows.csv", "metrics.json"] + [f"examples/{n}/manifest.json" for n in EXAMPLES]:
        assert (out / rel).read_bytes() == (REPORT / rel).read_bytes(), rel

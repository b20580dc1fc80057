"""End to end: `vtcsuite reproduce --quick` regenerates the committed reports/paper/metrics.json.

Slow (about 4 minutes on 2 cores): deselected by `./vtc test`; run with `./vtc test -m slow`.
CI runs the quick variants instead (tests/test_regression.py, tests/test_pipeline.py).
"""

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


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

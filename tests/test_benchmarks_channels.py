"""benchmarks/bench_channels.py --quick: the companion-channel cost table is printed, complete and
self-consistent (one subprocess, about 8 s: dfd_slanted at 64 px, one repeat)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_channels.py"
#: Rows timed directly (seconds > 0); the RGB extra and its parts below are differences of two timings
#: (a colour frame minus the same frame in luminance), of either sign when the machine is busy.
TIMED = ("Y", "Y build", "Y half a", "Y half b", "plates", "depth.Z", "coc_px", "aif.Y", "frame truth",
         "EXR write", "whole frame")
RGB_PARTS = ("RGB render", "RGB split", "RGB aif", "RGB EXR")
COMPANIONS = ("depth.Z", "coc_px", "aif.Y", "RGB extra", "frame truth", "EXR write")

pytestmark = pytest.mark.mitsuba


@pytest.fixture(scope="module")
def quick(mitsuba_variant):
    """``(stdout, rows)`` of ``--quick``; rows: stage -> (first_s, new_s, again_s, fraction)."""
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick"], check=False, cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = {}
    for line in proc.stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0] == "dfd_slanted":
            assert cells[1] == "64", line
            assert cells[2] not in rows, f"stage {cells[2]!r} printed twice"
            first, new, again = (float(c) for c in cells[4:7])
            assert cells[7].endswith(" %"), line
            rows[cells[2]] = (first, new, again, float(cells[7][:-2]) / 100)
    return proc.stdout, rows


def test_every_stage_is_printed_with_positive_seconds_and_fraction(quick):
    _, rows = quick
    assert set(rows) == set(TIMED) | {"RGB extra"} | set(RGB_PARTS)
    for stage in TIMED:
        first, new, again, frac = rows[stage]
        assert first > 0 and new > 0 and again > 0, (stage, rows[stage])
        assert 0 < frac < math.inf, (stage, frac)
    for stage in ("RGB extra",) + RGB_PARTS:  # differences: finite, of either sign
        assert all(math.isfinite(v) for v in rows[stage]), (stage, rows[stage])


def test_fractions_are_the_printed_seconds_over_the_defocused_render(quick):
    _, rows = quick
    ref = rows["Y"][2]
    assert rows["Y"][3] == 1.0
    for stage, (_, _, again, frac) in rows.items():
        # seconds printed to 1e-4 s, fractions to 1e-4: recompute within that rounding
        tol = 0.5e-4 / ref * (1 + abs(again) / ref) + 0.5e-4
        assert abs(frac - again / ref) <= tol, (stage, frac, again / ref)


def test_parts_add_up(quick):
    _, rows = quick
    col = 2
    rgb = sum(rows[k][col] for k in RGB_PARTS)
    assert abs(rows["RGB extra"][col] - rgb) <= 2.5e-4, (rows["RGB extra"][col], rgb)
    y = sum(rows[k][col] for k in ("Y build", "Y half a", "Y half b"))
    assert rows["Y"][col] >= y - 1.5e-4  # the mean of the halves comes on top


def test_stages_reproduce_render_scene_frame_and_the_run_says_how_it_ran(quick):
    out, _ = quick
    assert "drjit.set_thread_count(1)" in out and "single-threaded" in out
    assert "dfd_slanted 64 px: stages' sum" in out
    assert re.search(r"dfd_slanted 64 px: .*reproduce render_scene_frame's channels and header bit for bit: yes", out)
    # the kernel caches are emptied before the first frame: it compiles, the same frame again does not
    m = re.search(r"dfd_slanted 64 px: .*first frame: defocused render [0-9.]+ s, (\d+) kernel\(s\) compiled.*"
                  r"same frame again: [0-9.]+ s, (\d+) kernel\(s\) compiled", out)
    assert m and int(m.group(1)) > 0 and int(m.group(2)) == 0, m and m.groups()


def test_verdict_names_exactly_the_channels_at_or_above_ten_percent(quick):
    out, rows = quick
    lines = [ln for ln in out.splitlines() if "small fraction (< 10 %)" in ln]
    assert len(lines) == 1 and lines[0].startswith("dfd_slanted 64 px:"), lines
    verdict = lines[0].split("of the defocused render:", 1)[1].strip()
    big = {k for k in COMPANIONS if rows[k][3] >= 0.10}
    if big:
        assert verdict.startswith("no: ")
        named = set(re.findall(r"(?:^no: |; )([A-Za-z_.]+(?: [A-Za-z]+)?) [0-9.]+ % \(", verdict))
        assert named == big, (named, big, verdict)
    else:
        assert verdict.startswith("yes")

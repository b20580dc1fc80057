"""Scene sets (:mod:`vtcsuite.scenes.distribution`) and ``vtcsuite generate``
(:mod:`vtcsuite.experiments.generate`).

References are independent of the code under test: the bounds and shapes of the draws are checked
by brute force over many draws against closed forms (uniform and log-uniform quantiles, scipy's
truncated-normal mean, the weights of a choice as binomial proportions, dioptre spacing as equal
steps of 1/d); generated frames are compared byte for byte with the same scene rendered alone, in
another folder, in this process (a second route: no cluster), after a worker kill and after a
client kill. Every test that starts processes ends them (the cluster is closed by the code under
test; a client run as a subprocess has its own session, killed in a ``finally``).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_study import kill_session, session_left, session_members  # the /proc walk of the study tests

from vtcsuite.cli import main
from vtcsuite.datasets import DatasetError, verify_dataset
from vtcsuite.errors import SpecError, UsageError
from vtcsuite.experiments.generate import INDEX, dry_run, format_dry_run, generate, parse_selection, scene_folder
from vtcsuite.experiments.study import KILL_WORKER_ONCE_ENV
from vtcsuite.render.scene import render_scene_dataset
from vtcsuite.scenes.distribution import MAX_DRAWS, load_scene_set, parse_scene_set, scene_seed

TINY = """
name = "tiny"
kind = "scene_set"
[scene.camera]
resolution_px = [48, 48]
fov_x_deg = 30.0
aperture_radius_mm = {uniform = [3.0, 6.0]}
[scene.camera.focus_stack]
slices = 3
near_mm = {uniform = [180.0, 250.0]}
far_mm = {uniform = [600.0, 900.0]}
[scene.background]
texture = {choice = ["noise_b100", "checker"]}
distance_mm = {log_uniform = [300.0, 800.0]}
[scene.render]
renderer = "reference"
[scene.iqm]
Lc = 2
Lr = 2
grid = [2, 2]
"""

RICH = """
name = "rich"
kind = "scene_set"
[scene.camera]
resolution_px = [64, 64]
fov_x_deg = {choice = [25.0, 30.0, 35.0], weights = [1, 2, 1]}
aperture_radius_mm = {uniform = [3.0, 6.0]}
[scene.camera.focus_stack]
slices = {integers = [2, 6]}
near_mm = {uniform = [180.0, 260.0]}
far_mm = {log_uniform = [700.0, 1400.0]}
spacing = "dioptre"
[scene.background]
texture = {choice = [{library = "procedural"}, "gravel"], weights = [3, 1]}
distance_mm = {log_uniform = [500.0, 1200.0]}
slant_deg = [{normal = [0.0, 12.0], within = [-20.0, 30.0]}, {uniform = [-25.0, 25.0]}]
[scene.occluders]
count = {integers = [0, 2]}
texture = {library = ["pebbles", "weave"]}
distance_fraction = {uniform = [0.3, 0.75]}
size_fraction = [{uniform = [0.15, 0.45]}, 0.3]
centre_fraction = [{uniform = [-0.7, 0.7]}, {uniform = [-0.5, 0.5]}]
[scene.render]
spp = 8
"""


def write(tmp_path, text, name="set.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def frames_bytes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted((folder / "frames").rglob("*.exr"))}


# -- seeds and draws ------------------------------------------------------------------------------
def test_scene_seed_is_a_hash_of_the_set_seed_and_the_index():
    seeds = [scene_seed(7, i) for i in range(200)]
    assert len(set(seeds)) == 200 and all(0 <= s < 2 ** 31 for s in seeds)
    assert scene_seed(7, 3) == scene_seed(7, 3)
    # not S + i: scene i of seed S differs from scene i - 1 of seed S + 1, and consecutive seeds are unrelated
    assert all(scene_seed(7, i) != scene_seed(8, i - 1) for i in range(1, 50))
    assert np.std(np.diff(seeds)) > 1e8


def test_draws_are_reproducible_and_independent_of_the_other_scenes(tmp_path):
    a = load_scene_set(write(tmp_path, RICH))
    b = load_scene_set(write(tmp_path, RICH, "copy.toml"))
    for i in (0, 5, 17):
        da, db = a.draw(i, scene_seed(3, i)), b.draw(i, scene_seed(3, i))
        assert da.spec.digest == db.spec.digest and da.data == db.data
        assert da.spec.render.seed == scene_seed(3, i) and da.spec.name == f"rich-{i:05d}"
    assert a.draw(5, scene_seed(3, 5)).spec.digest != a.draw(5, scene_seed(4, 5)).spec.digest
    # a subset plans the same scenes as the whole set
    whole = dry_run(a, n=8, seed=3, calibration_frames=0)["scenes"]
    part = dry_run(a, n=8, seed=3, scenes=[2, 6], calibration_frames=0)["scenes"]
    assert [s for s in whole if s["index"] in (2, 6)] == part


def test_draws_stay_within_their_bounds_and_follow_their_distributions(tmp_path):
    """Brute force over 300 drawn scenes: every value inside its support, the weights of the choices
    as binomial proportions (5 sigma), log-uniform and uniform medians, the truncated normal's mean
    against scipy's closed form, dioptre spacing, occluders in front of the background by construction."""
    from scipy.stats import truncnorm

    sset = load_scene_set(write(tmp_path, RICH))
    n = 300
    drawn = [sset.draw(i, scene_seed(11, i)) for i in range(n)]
    fov, ap, bg, sx, sy, slices, procedural, occ_counts = [], [], [], [], [], [], 0, []
    for d in drawn:
        s = d.spec
        fov.append(s.camera.fov_x_deg)
        ap.append(s.camera.aperture_radius_mm)
        bg.append(s.background.distance_mm)
        sx.append(s.background.slant_deg[0])
        sy.append(s.background.slant_deg[1])
        f = s.focus_distances_mm
        slices.append(len(f))
        assert 180.0 <= f[0] <= 260.0 and 700.0 <= f[-1] <= 1400.0
        inv = 1.0 / np.asarray(f)
        assert np.allclose(np.diff(inv), np.diff(inv)[0], rtol=1e-9, atol=0)  # equal steps in dioptres
        procedural += s.background.texture != "gravel"
        occ_counts.append(len(s.occluders))
        H = s.width_px / s.focal_length_px  # the view's width at 1 mm depth
        for o in s.occluders:
            frac = o.distance_mm / s.background.distance_mm
            assert 0.3 <= frac <= 0.75 and o.texture in ("pebbles", "weave")
            assert 0.15 * o.distance_mm * H * (1 - 1e-12) <= o.size_mm[0] <= 0.45 * o.distance_mm * H * (1 + 1e-12)
            assert abs(o.centre_mm[0]) <= 0.7 * 0.5 * o.distance_mm * H * (1 + 1e-12)
    ap, bg, sx, sy = map(np.asarray, (ap, bg, sx, sy))
    assert ap.min() >= 3.0 and ap.max() <= 6.0 and bg.min() >= 500.0 and bg.max() <= 1200.0
    assert sx.min() >= -20.0 and sx.max() <= 30.0 and sy.min() >= -25.0 and sy.max() <= 25.0
    assert set(slices) <= {2, 3, 4, 5, 6} and len(set(slices)) == 5 and set(occ_counts) == {0, 1, 2}
    sigma = lambda p: 5 * np.sqrt(p * (1 - p) / n)
    assert abs(np.mean(np.asarray(fov) == 30.0) - 0.5) < sigma(0.5)
    assert abs(procedural / n - 0.75) < sigma(0.75)
    assert abs(np.mean(ap < 4.5) - 0.5) < sigma(0.5)                          # uniform median
    assert abs(np.mean(bg < np.sqrt(500.0 * 1200.0)) - 0.5) < sigma(0.5)       # log-uniform: geometric median
    ref = truncnorm((-20.0 - 0.0) / 12.0, (30.0 - 0.0) / 12.0, loc=0.0, scale=12.0)
    # the redraws of invalid scenes could bias the slants; their mean still matches the closed form
    assert abs(sx.mean() - ref.mean()) < 5 * ref.std() / np.sqrt(n)


def test_the_example_set_draws_what_it_says():
    """scenes/dfd_random.toml: focal stacks of 5 slices at 128 px, 0-2 occluders, slanted backgrounds,
    library textures (40 scenes drawn)."""
    from vtcsuite.scenes.textures import TEXTURES

    sset = load_scene_set("dfd_random")
    assert sset.source == "scenes/dfd_random.toml"
    drawn = [sset.draw(i, scene_seed(1, i)).spec for i in range(40)]
    assert all(len(s.focus_distances_mm) == 5 and (s.width_px, s.height_px) == (128, 128) for s in drawn)
    assert {len(s.occluders) for s in drawn} == {0, 1, 2}
    assert all(any(s.background.slant_deg) for s in drawn)
    assert all(t in TEXTURES for s in drawn for t in s.texture_names())
    assert all({"Y", "depth.Z", "coc_px", "aif.Y"} <= set(s.channels()) for s in drawn)


def test_files_glob_is_resolved_against_the_spec_folder_sorted_and_drawn(tmp_path, monkeypatch):
    from skimage.io import imsave

    photos = tmp_path / "sets" / "photos"
    photos.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for name in ("b.png", "a.png", "c.png"):
        imsave(photos / name, (rng.random((32, 32)) * 255).astype(np.uint8), check_contrast=False)
    (photos / "notes.txt").write_text("not an image")  # matched by a glob "photos/*" too: not an image, not drawn
    text = TINY.replace('texture = {choice = ["noise_b100", "checker"]}',
                        'texture = {choice = [{files = "photos/*.png"}, "checker"], weights = [3, 1]}')
    spec = write(tmp_path / "sets", text)
    monkeypatch.chdir(tmp_path)  # the pattern resolves against the spec's folder, not here
    sset = load_scene_set(spec)
    expect = [str((photos / n).resolve()) for n in ("a.png", "b.png", "c.png")]
    assert sset.file_lists["scene.background.texture.choice[0]"] == expect
    seen = {sset.draw(i, scene_seed(0, i)).spec.background.texture for i in range(60)}
    assert seen == {*expect, "checker"}
    # a folder works as a pattern; a glob matching nothing is an error naming the key and the pattern
    assert load_scene_set(write(tmp_path / "sets", text.replace("photos/*.png", "photos"), "f.toml")).file_lists[
        "scene.background.texture.choice[0]"] == expect
    assert load_scene_set(write(tmp_path / "sets", text.replace("photos/*.png", "photos/*"), "h.toml")).file_lists[
        "scene.background.texture.choice[0]"] == expect
    with pytest.raises(SpecError, match=r"scene\.background\.texture\.choice\[0\]\.files: 'photos/\*\.jpg' matches no"):
        load_scene_set(write(tmp_path / "sets", text.replace("photos/*.png", "photos/*.jpg"), "g.toml"))


@pytest.mark.parametrize("old,new,match", [
    ('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {uniform = [6.0, 3.0]}',
     r"set\.toml: scene\.camera\.aperture_radius_mm\.uniform: \[6\.0, 3\.0\]: lo must not exceed hi"),
    ('distance_mm = {log_uniform = [300.0, 800.0]}', 'distance_mm = {log_uniform = [0.0, 800.0]}',
     r"scene\.background\.distance_mm\.log_uniform: \[0\.0, 800\.0\]: lo must be > 0"),
    ('distance_mm = {log_uniform = [300.0, 800.0]}', 'distance_mm = {normal = [500.0, 50.0]}',
     r"scene\.background\.distance_mm: .*needs within"),
    ('texture = {choice = ["noise_b100", "checker"]}', 'texture = {choice = ["noise_b100", "checker"], weights = [1]}',
     r"scene\.background\.texture\.weights: \[1\]: must be 2 finite numbers"),
    ('texture = {choice = ["noise_b100", "checker"]}', 'texture = {library = ["noise_b100", "marble"]}',
     r"scene\.background\.texture\.library: 'marble' is not a library texture"),
    ('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {uniform = [3.0, 6.0], scale = 2}',
     r"scene\.camera\.aperture_radius_mm\.scale: unknown key of a uniform distribution"),
    ('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {files = "*.png"}',
     r"scene\.camera\.aperture_radius_mm: .*a files draw is for a texture key only"),
    ('renderer = "reference"', 'renderer = "reference"\nseed = 4',
     r"scene\.render\.seed = 4: each scene's seed comes from --seed"),
    ('slices = 3', 'slices = 3\nstep = 2', r"scene\.camera\.focus_stack\.step: unknown key"),
    # an impossible distribution: every draw of the aperture is out of its key's range
    ('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {uniform = [-6.0, -3.0]}',
     rf"scene 0 .*all {MAX_DRAWS} draws of the distribution failed with the same problem .*aperture_radius_mm"),
])
def test_a_bad_distribution_is_an_error_naming_the_file_key_and_value(tmp_path, old, new, match):
    assert old in TINY
    with pytest.raises(SpecError, match=match):
        load_scene_set(write(tmp_path, TINY.replace(old, new)))


@pytest.mark.parametrize("old,new,match", [
    # the review's cases: errors that do not depend on the draw, named at once (file, key, value)
    ('fov_x_deg = 30.0', 'fov_x_deg = 30.0\nbogus = 3', r"set\.toml: unknown key scene\.camera\.bogus \(known in .*fix it"),
    ('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {unifrm = [3.0, 6.0]}',
     r"set\.toml: scene\.camera\.aperture_radius_mm\.unifrm: .*'unifrm' is no distribution .*'uniform'"),
    ('slices = 3', 'slices = 0', r"set\.toml: scene\.camera\.focus_stack\.slices = 0: must be an integer in \[1, 1000\]"),
    ('slices = 3', 'slices = {integers = [0, 4]}', r"scene\.camera\.focus_stack\.slices = .*must be an integer in"),
    ('far_mm = {uniform = [600.0, 900.0]}', 'far_mm = 150.0', r"focus_stack: near_mm = .* is never below far_mm = 150"),
    ('texture = {choice = ["noise_b100", "checker"]}', 'texture = {choice = ["noise_b100", "nosuch"]}',
     (r"set\.toml: scene\.background\.texture\.choice\[1\]: 'nosuch' is neither a library texture .*nor an existing "
      r"file \(resolved against the spec's folder")),
    ('renderer = "reference"', 'renderer = "reference"\nspp = 0', r"set\.toml: .*render\.spp.*a fixed value"),
    # a new user's trial: a key with a capital letter, and an unknown table, were redrawn 64 times
    ('Lc = 2', 'Lc = 2\nLx = 1', r"set\.toml: unknown key scene\.iqm\.Lx \(known in \[scene\.iqm\]: .*fix it in the file"),
    ('[scene.render]', '[scene.bogus_table]\nx = 1\n[scene.render]',
     r"set\.toml: unknown key scene\.bogus_table \(known in \[scene\]: .*fix it in the file"),
    # a misspelt key whose value is a draw: named at once, without the value drawn (was "no valid scene in 64
    # draws ... the last draw: unknown key camera.aperture_radus_mm = 5.97")
    ('aperture_radius_mm = {uniform', 'aperture_radus_mm = {uniform',
     r"set\.toml: unknown key scene\.camera\.aperture_radus_mm \(known in \[scene\.camera\]: [^=]*fix it in the file\)$"),
])
def test_an_error_that_no_draw_changes_is_named_at_load_without_redrawing(tmp_path, monkeypatch, old, new, match):
    """An unknown key, a misspelt distribution, a fixed value out of range, an unknown texture name inside
    a choice: reported at load, naming the file, the key and the value, after at most FIXED_AFTER draws (64
    before: "no valid scene in 64 draws")."""
    import vtcsuite.scenes.distribution as dist
    calls = []
    real = dist.parse_scene_spec
    monkeypatch.setattr(dist, "parse_scene_spec", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert old in TINY
    with pytest.raises(SpecError, match=match) as e:
        load_scene_set(write(tmp_path, TINY.replace(old, new)))
    assert "64 draws" not in str(e.value) and len(calls) <= dist.FIXED_AFTER


def test_draw_dependent_failures_are_still_redrawn_and_a_constant_one_says_so(tmp_path):
    """A choice whose one item is invalid (a key a distribution sets): scenes redraw and load (the fixed-value
    shortcut does not fire); a distribution every draw of which fails with the same message says so."""
    import vtcsuite.scenes.distribution as dist
    half = TINY.replace('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {choice = [-1.0, 4.0]}')
    sset = load_scene_set(write(tmp_path, half))
    drawn = [sset.draw(i, scene_seed(3, i)) for i in range(12)]
    assert all(d.spec.camera.aperture_radius_mm == 4.0 for d in drawn) and any(d.draws > 1 for d in drawn)
    never = TINY.replace('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {choice = [-1.0]}')
    with pytest.raises(SpecError, match=rf"all {dist.MAX_DRAWS} draws of the distribution failed with the same "
                                        r"problem \(the last: .*aperture_radius_mm"):
        load_scene_set(write(tmp_path, never, "never.toml"))
    # the same problem with another value at each draw (a support that lies outside the values allowed)
    negative = TINY.replace('aperture_radius_mm = {uniform = [3.0, 6.0]}', 'aperture_radius_mm = {uniform = [-6.0, -3.0]}')
    with pytest.raises(SpecError, match=rf"all {dist.MAX_DRAWS} draws of the distribution failed with the same "
                                        r"problem \(the last: camera\.aperture_radius_mm must be > 0, got -[\d.]+\): its "
                                        r"support may lie outside"):
        load_scene_set(write(tmp_path, negative, "negative.toml"))


def test_occluder_fractions_outside_their_range_are_refused_at_load():
    base = {"name": "s", "kind": "scene_set", "scene": {
        "camera": {"resolution_px": [32, 32], "fov_x_deg": 30.0, "aperture_radius_mm": 4.0, "focus_distance_mm": 200.0},
        "background": {"texture": "checker", "distance_mm": 600.0}, "iqm": {"Lc": 2, "Lr": 2},
        "occluders": {"count": 1, "texture": "weave", "distance_fraction": {"uniform": [0.5, 1.2]},
                      "size_fraction": [0.2, 0.2]}}}
    with pytest.raises(SpecError, match=r"x\.toml: scene\.occluders\.distance_fraction = .*1\.2.*in \(0, 1\)"):
        parse_scene_set(base, source="x.toml")
    base["scene"]["occluders"]["distance_fraction"] = 0.5
    base["scene"]["occluders"]["count"] = {"uniform": [0, 2]}
    with pytest.raises(SpecError, match=r"scene\.occluders\.count = .*must be an integer"):
        parse_scene_set(base, source="x.toml")


def test_parse_selection():
    assert parse_selection("17", 20) == [17]
    assert parse_selection("10:13", 20) == [10, 11, 12]
    assert parse_selection("18:,0,:2", 20) == [0, 1, 18, 19]
    for bad in ("20", "5:5", "a", "-1", "3:99"):
        with pytest.raises(UsageError, match=r"--scenes"):
            parse_selection(bad, 20)


def test_dry_run_prints_ranges_counts_and_an_estimate_and_writes_nothing(tmp_path, capsys):
    spec = write(tmp_path, TINY)
    out = tmp_path / "out"
    assert main(["generate", str(spec), "--n", "4", "--seed", "2", "--out", str(out), "--dry-run", "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert "4 scene(s)" in text and "12 frames" in text and "camera.aperture_radius_mm" in text
    assert "estimate on this machine" in text and "on 2 worker(s)" in text and "measured" in text
    assert not out.exists()
    doc = dry_run(load_scene_set(spec), n=4, seed=2, calibration_frames=1)
    r = doc["summary"]["ranges"]["camera.aperture_radius_mm"]
    drawn = [load_scene_set(spec).draw(i, scene_seed(2, i)).spec.aperture_radius_mm for i in range(4)]
    assert (r["min"], r["max"]) == (min(drawn), max(drawn)) and doc["estimate"]["bytes"] > 0
    assert "frames" in format_dry_run(doc)
    # the disk: the calibration frame's bytes per channel times every scene's frames and channels (4 grey each)
    e = doc["estimate"]
    per_channel = float(np.mean(e["bytes_per_frame"])) / 4  # the calibration frames (one per worker), averaged
    assert doc["colour_scenes"] == 0 and "colour scenes (R, G, B" in format_dry_run(doc)
    assert e["bytes"] == pytest.approx(sum(3 * 4 * per_channel for _ in range(4)), abs=1)  # int() of a mean
    # the time: frames x mean seconds a frame / workers, plus one worker's texture set-up and start-up (its
    # process, imports and first render's set-up, measured: the workers start side by side)
    assert e["startup_s"] > 0 and e["texture_s"] >= 0
    assert e["seconds"] == pytest.approx(12 * e["seconds_per_frame_mean"] / e["workers"] + e["texture_s"]
                                         + e["startup_s"], rel=1e-12)
    assert "start-up" in format_dry_run(doc)


def test_calibration_renders_side_by_side_as_the_workers_do(monkeypatch):
    """With ``workers`` W, W child processes, each started (in ``submit``) with its own empty kernel cache, time
    the same frames at once, and a frame's time is their mean; each pool ends while its folder still exists,
    and every folder is gone after; this process's HOME is as it was."""
    import concurrent.futures as cf

    from vtcsuite.experiments import generate as G

    homes, calls, ended = [], [], []
    home_before = os.environ.get("HOME")

    class FakePool:
        def __init__(self, n, mp_context=None):
            self.home = None

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            ended.append(Path(self.home).is_dir())
            return False

        def submit(self, fn, scenes, frames):
            self.home = os.environ["HOME"]  # what a spawned child takes as it starts
            homes.append(self.home)
            k = len(calls)
            calls.append((fn, list(scenes), frames))
            f = cf.Future()
            f.set_result((time.time(), {"seconds_per_frame": [1.0 + k, 3.0 + k], "startup_s": 0.5, "texture_s": 0.1,
                                        "bytes_per_frame": [10, 10], "frame_overhead_bytes": [1, 1],
                                        "channel_bytes": {"Y": [5, 5]},
                                        "how": "measured: one frame of each of the first 2 scene(s) rendered on "
                                               "one thread in a process with"}))
            return f

    monkeypatch.setattr("concurrent.futures.ProcessPoolExecutor", FakePool)
    cal = G.calibrate(list(range(10)), frames=2, workers=3)
    assert len(homes) == 3 and len(set(homes)) == 3 and home_before not in homes
    assert os.environ.get("HOME") == home_before
    assert ended == [True, True, True] and not any(Path(h).exists() for h in homes)
    # 2 x 3 scenes spread over the 10 (first and last among them), each child its own 2, not all 10
    assert G.calibration_sample(list(range(10)), 6) == [0, 2, 4, 5, 7, 9]
    assert [(fn, sc, n) for fn, sc, n in calls] == [(G._calibrate_in_child, [0, 5], 2),
                                                    (G._calibrate_in_child, [2, 7], 2),
                                                    (G._calibrate_in_child, [4, 9], 2)]
    assert cal["seconds_per_frame"] == [1.0, 3.0, 2.0, 4.0, 3.0, 5.0] and cal["texture_s"] == pytest.approx(0.1)
    assert cal["startup_s"] >= 0.5 and "in 3 process(es) side by side" in cal["how"]
    assert G.calibration_sample([1, 2], 6) == [1, 2]


def test_dry_run_of_a_set_rendered_on_a_gpu_estimates_the_one_worker_it_runs_on(tmp_path, monkeypatch):
    """A set whose scenes render on a CUDA variant runs on one worker (one device) unless told otherwise: the dry
    run calibrates and divides by that one, not by the cores; --workers still decides when given."""
    from vtcsuite.experiments import generate as G

    seen = []

    def fake_calibrate(scenes, *, frames, workers):
        seen.append(workers)
        return {"seconds_per_frame": [1.0], "texture_s": 0.0, "startup_s": 0.0, "bytes_per_frame": [1000],
                "channel_bytes": {"Y": [500]}, "frame_overhead_bytes": [100], "how": "fake"}

    monkeypatch.setattr(G, "calibrate", fake_calibrate)
    monkeypatch.setattr(G, "default_workers", lambda: 4)
    sset = load_scene_set(write(tmp_path, TINY))
    monkeypatch.setattr(G, "scene_variants", lambda drawn: {"cuda_ad_rgb"})
    assert G.dry_run(sset, n=2, seed=1)["estimate"]["workers"] == 1
    assert G.dry_run(sset, n=2, seed=1, workers=3)["estimate"]["workers"] == 3
    monkeypatch.setattr(G, "scene_variants", lambda drawn: {"llvm_ad_rgb"})
    assert G.dry_run(sset, n=2, seed=1)["estimate"]["workers"] == 4
    assert seen == [1, 3, 4]
    assert G.run_workers(None, "tcp://h:1", {"cuda_ad_rgb"}) is None  # a scheduler's workers are its own


# -- generate, end to end -------------------------------------------------------------------------
def test_generate_end_to_end_resumes_scenes_and_frames_matches_scenes_rendered_alone(tmp_path):
    """Three scenes on one worker, into a folder where scene 0 was already rendered whole and scene 1
    had one committed frame (a killed run, rendered in this process): those four frames are kept (same
    file, same bytes), the other five rendered on the cluster; every scene's frames equal the same scene
    rendered alone in another folder in this process (no cluster); each worker loads a library texture
    once, though two scenes share one."""
    spec = write(tmp_path, TINY)
    sset = load_scene_set(spec)
    out = tmp_path / "set"
    drawn = [sset.draw(i, scene_seed(5, i)) for i in range(3)]
    render_scene_dataset(drawn[0].spec, out / "scene-00000", progress=False, in_process=True)
    render_scene_dataset(drawn[1].spec, out / "scene-00001", progress=False, in_process=True, max_frames=1)
    before = {p: (p.stat().st_ino, p.read_bytes()) for p in out.rglob("*.exr")}
    assert len(before) == 4
    doc = generate(sset, out, n=3, seed=5, workers=1, progress=False)
    assert doc["run"]["kept"] == 4 and doc["run"]["rendered"] == 5 and doc["run"]["frames_per_s"] > 0
    for p, (ino, data) in before.items():
        assert p.stat().st_ino == ino and p.read_bytes() == data
    index = json.loads((out / INDEX).read_text())
    assert index["status"] == "complete" and index["seed"] == 5 and index["set_digest"] == sset.digest
    assert [e["folder"] for e in index["scenes"]] == ["scene-00000", "scene-00001", "scene-00002"]
    assert all(e["status"] == "complete" and e["frames"] == 3 for e in index["scenes"])
    for e, d in zip(index["scenes"], drawn):
        folder = out / e["folder"]
        assert verify_dataset(folder).ok
        m = json.loads((folder / "manifest.json").read_text())
        assert m["spec_digest"] == e["spec_digest"] == d.spec.digest and e["seed"] == scene_seed(5, e["index"])
        assert m["spec"]["render"]["seed"] == e["seed"] and m["spec"]["name"] == f"tiny-{e['index']:05d}"
        alone = tmp_path / f"alone{e['index']}"
        render_scene_dataset(d.spec, alone, progress=False, in_process=True)
        assert len(frames_bytes(alone)) == 3 and frames_bytes(folder) == frames_bytes(alone)
    textures = [d.spec.background.texture for d in drawn]
    assert len(textures) > len(set(textures))  # two scenes share a texture
    (gens,) = index["texture_generations"].values()
    assert all(v <= 1 for v in gens["generated"].values())  # generated at most once (0: the machine's cache)
    assert gens["loads"] <= len(set(textures))               # and loaded once per worker, not once per scene


@pytest.mark.slow
def test_subset_rendered_alone_on_the_cluster_after_a_worker_kill_is_byte_identical(tmp_path, monkeypatch):
    """Scene 2 of a 3-scene set rendered alone (``scenes=[2]``) into another folder while its worker is
    SIGKILLed once (Dask reschedules the frame): the same bytes as in the full run. With the machine's
    texture cache off, the worker of the full run generates each library texture exactly once."""
    monkeypatch.setenv("VTCSUITE_CACHE_DIR", "")
    sset = load_scene_set(write(tmp_path, TINY))
    out = tmp_path / "set"
    generate(sset, out, n=3, seed=5, workers=1, progress=False)
    index = json.loads((out / INDEX).read_text())
    textures = [sset.draw(i, scene_seed(5, i)).spec.background.texture for i in range(3)]
    (gens,) = index["texture_generations"].values()
    assert gens["generated"] == {t: 1 for t in set(textures)} and gens["loads"] == len(set(textures))
    marker = tmp_path / "killed-once"
    monkeypatch.setenv(KILL_WORKER_ONCE_ENV, str(marker))
    alone = tmp_path / "alone"
    generate(sset, alone, n=3, seed=5, scenes=[2], workers=1, progress=False)
    monkeypatch.delenv(KILL_WORKER_ONCE_ENV)
    assert marker.exists()  # a worker was killed during the run
    assert sorted(p.name for p in alone.iterdir() if p.name.startswith("scene-")) == ["scene-00002"]
    full = frames_bytes(out / "scene-00002")
    assert len(full) == 3 and frames_bytes(alone / "scene-00002") == full


def test_generate_refuses_a_folder_of_user_files_and_another_seed(tmp_path, capsys):
    spec = write(tmp_path, TINY)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    assert main(["generate", str(spec), "--n", "1", "--out", str(out), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "mine.txt" in err and "--overwrite" in err and (out / "mine.txt").read_text() == "keep me"
    assert main(["generate", str(spec), "--n", "1", "--out", str(out), "--scenes", "3", "--quiet"]) == 2
    assert "--scenes '3'" in capsys.readouterr().err
    assert main(["generate", str(tmp_path / "nope.toml"), "--n", "1", "--out", str(out)]) == 2
    bad = write(tmp_path, TINY.replace("[3.0, 6.0]", "[6.0, 3.0]"), "bad.toml")
    assert main(["generate", str(bad), "--n", "1", "--out", str(tmp_path / "o2"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: scene.camera.aperture_radius_mm.uniform: [6.0, 3.0]" in err and not (tmp_path / "o2").exists()


def test_generate_terminated_says_so_in_one_line_without_the_clusters_farewells(tmp_path, capsys):
    """SIGTERM after the first committed frame: exit 143, the last line says the run was terminated and that the
    same command goes on, and nothing of the local cluster's shutdown (a worker removed with a task it had
    computed, futures cancelled) is printed as a warning; no process of the session stays."""
    spec = write(tmp_path, TINY)
    cmd = [sys.executable, "-m", "vtcsuite", "generate", str(spec), "--n", "2", "--seed", "4", "--out",
           str(tmp_path / "set"), "--workers", "2", "--quiet"]
    env = {**os.environ, "VTCSUITE_TEST_KILL_AFTER": "1", "VTCSUITE_TEST_KILL_SIGNAL": "TERM"}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        _, err = proc.communicate(timeout=240)
        assert proc.returncode == 143, err
        lines = err.strip().splitlines()
        assert lines[-1] == ("vtcsuite generate: terminated; the frames committed so far are kept: the same "
                             "command goes on from them")
        assert not [ln for ln in lines if "WARNING" in ln or "distributed" in ln or "Traceback" in ln], err
        assert session_left(proc.pid) == []
    finally:
        kill_session(proc.pid)
    # the index says what the stop left: a stopped run's record, no scene "failed" (their frames were cancelled)
    doc = json.loads((tmp_path / "set" / "generate.json").read_text())
    assert doc["status"] == "stopped" and doc["run"]["stopped"] is True and doc["runs"][-1] == doc["run"]
    assert doc["run"]["rendered"] >= 1 and doc["run"]["scenes_per_s"] is None
    assert {e["status"] for e in doc["scenes"]} <= {"pending", "partial", "complete"}
    assert not any("error" in e for e in doc["scenes"])
    # verify: the set does not verify (exit 3, not a bad input's 2), each unfinished scene named
    r = subprocess.run([sys.executable, "-m", "vtcsuite", "verify", str(tmp_path / "set")], capture_output=True,
                       text=True)
    unfinished = [e["folder"] for e in doc["scenes"] if e["status"] != "complete"]
    assert r.returncode == 3 and unfinished, r.stdout + r.stderr
    assert all(f"incomplete  {f}: status" in r.stdout for f in unfinished) and "the set is incomplete" in r.stderr
    # the same command goes on, and then the set verifies
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert main(["verify", str(tmp_path / "set")]) == 0
    # a complete scene's folder gone: named, the others verified, exit 3 (not a bad input's 2)
    import shutil

    shutil.rmtree(tmp_path / "set" / "scene-00001")
    assert main(["verify", str(tmp_path / "set")]) == 3
    assert "missing  scene-00001: listed in generate.json" in capsys.readouterr().out


@pytest.mark.slow
def test_generate_killed_then_rerun_keeps_committed_frames_and_matches_a_clean_run(tmp_path):
    """`vtcsuite generate` SIGKILLed after its 2nd committed frame: nothing of its session stays alive;
    the rerun keeps every frame committed before the kill (same bytes, same file) and ends with frames
    identical to the scenes rendered in this process."""
    spec = write(tmp_path, TINY)
    out = tmp_path / "set"
    cmd = [sys.executable, "-m", "vtcsuite", "generate", str(spec), "--n", "3", "--seed", "9", "--out", str(out),
           "--workers", "1", "--quiet"]
    env = {**os.environ, "VTCSUITE_TEST_KILL_AFTER": "2"}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.communicate(timeout=240)
        assert proc.returncode == -signal.SIGKILL
        assert session_left(proc.pid) == []
    finally:
        kill_session(proc.pid)
    before = {}
    for folder in sorted(out.glob("scene-*")):
        for p in (folder / "frames").rglob("*.exr"):
            before[p] = (p.stat().st_ino, p.read_bytes())
    assert 2 <= len(before) < 9
    index = json.loads((out / INDEX).read_text())
    assert index["status"] == "rendering"  # the index says the run did not end
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, check=False)
    assert r.returncode == 0, r.stderr
    index = json.loads((out / INDEX).read_text())
    assert index["status"] == "complete" and index["run"]["kept"] >= len(before) >= 2
    assert index["run"]["rendered"] == 9 - index["run"]["kept"]
    for p, (ino, data) in before.items():
        assert p.stat().st_ino == ino and p.read_bytes() == data
    sset = load_scene_set(spec)
    for i in range(3):
        ref = tmp_path / f"ref{i}"
        render_scene_dataset(sset.draw(i, scene_seed(9, i)).spec, ref, progress=False, in_process=True)
        assert frames_bytes(out / scene_folder(i)) == frames_bytes(ref)


MITSUBA = """
name = "mit"
kind = "scene_set"
[scene.camera]
resolution_px = [48, 48]
fov_x_deg = 30.0
aperture_radius_mm = {uniform = [3.0, 6.0]}
[scene.camera.focus_stack]
slices = 2
near_mm = {uniform = [180.0, 250.0]}
far_mm = {uniform = [600.0, 900.0]}
[scene.background]
texture = {choice = ["noise_b100", "checker"]}
distance_mm = {log_uniform = [400.0, 800.0]}
slant_deg = [0.0, {uniform = [-20.0, 20.0]}]
[scene.occluders]
count = {integers = [0, 1]}
texture = "checker"
distance_fraction = {uniform = [0.4, 0.7]}
size_fraction = [0.3, 0.3]
centre_fraction = [{uniform = [-0.5, 0.5]}, 0.0]
[scene.render]
spp = 4
[scene.iqm]
Lc = 2
Lr = 2
grid = [2, 2]
"""


@pytest.mark.slow
def test_scheduler_of_dask_command_line_tools_with_a_worker_killed_mid_run(tmp_path):
    """``--scheduler`` against ``dask scheduler`` and two ``dask worker`` processes (no nanny, so a killed
    worker stays dead) started with Dask's own command-line tools; after the 2nd committed frame one
    worker is SIGKILLed: the run completes on the other, with Mitsuba frames byte-identical to a clean
    run on a LocalCluster. Every process started here is killed in the ``finally``."""
    from dask.distributed import Client

    sset = load_scene_set(write(tmp_path, MITSUBA))
    clean = tmp_path / "clean"
    generate(sset, clean, n=3, seed=4, workers=1, progress=False)
    dask_bin = Path(sys.executable).parent / "dask"
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    procs = []
    try:
        procs.append(subprocess.Popen([str(dask_bin), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      stdout=log, stderr=log, start_new_session=True))
        t_end = time.monotonic() + 60
        while not (sched_file.is_file() and sched_file.stat().st_size) and time.monotonic() < t_end:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for k in range(2):
            procs.append(subprocess.Popen([str(dask_bin), "worker", address, "--nthreads", "1", "--no-nanny",
                                           "--no-dashboard", "--name", f"w{k}"],
                                          stdout=log, stderr=log, start_new_session=True))
        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        victim = procs[1]
        killed = []

        def committed(index, task, entry):
            if not killed and sum(1 for _ in (tmp_path / "via").rglob("*.exr")) >= 2:
                killed.append(victim.poll() is None)
                os.kill(victim.pid, signal.SIGKILL)

        doc = generate(sset, tmp_path / "via", n=3, seed=4, scheduler=address, progress=False,
                       on_frame_committed=committed)
        assert killed == [True] and victim.wait(timeout=30) == -signal.SIGKILL
        assert doc["status"] == "complete" and doc["run"]["rendered"] == doc["run"]["total"] == 6
        assert doc["run"]["scheduler"] == address
        for i in range(3):
            want = frames_bytes(clean / scene_folder(i))
            assert len(want) == 2 and frames_bytes(tmp_path / "via" / scene_folder(i)) == want
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=30)
        log.close()
    for p in procs:
        assert session_members(p.pid) == []


def _old_set_folder(tmp_path, sset, seed, indexes):
    """A set folder as an earlier ``generate`` left it: scenes ``indexes`` drawn with ``seed``, rendered in
    this process, and its generate.json (written here, the shape generate writes)."""
    out = tmp_path / "set"
    entries = []
    for i in indexes:
        d = sset.draw(i, scene_seed(seed, i))
        render_scene_dataset(d.spec, out / scene_folder(i), progress=False, in_process=True)
        entries.append({"index": i, "folder": scene_folder(i), "name": d.spec.name, "seed": d.seed,
                        "spec_digest": d.spec.digest, "frames": len(d.spec.frame_ids()), "status": "complete"})
    doc = {"format": "vtcsuite-generate/1", "name": sset.name, "set_digest": sset.digest, "seed": seed,
           "n": len(indexes), "scenes": entries, "status": "complete"}
    from vtcsuite.fileio import write_json_atomic
    from vtcsuite.outputs import output_folder
    with output_folder(out, overwrite=True):
        write_json_atomic(out / INDEX, doc)  # the suite's write: its inventory lists it
    return out


def test_overwrite_with_another_draw_removes_the_earlier_scenes_it_does_not_include(tmp_path, capsys):
    """The review's case: a set of 3 scenes (seed 1), then ``--n 1 --seed 2 --overwrite``: scene-00001 and
    scene-00002 of the old set are gone (every file in them the suite's), except that a user's file put
    into scene-00002 is kept byte for byte, with its folder, and named in a note; generate.json lists
    only the new scene, whose frames are those of the same scene rendered alone."""
    from vtcsuite.experiments.generate import remove_dropped_scenes
    sset = load_scene_set(write(tmp_path, TINY))
    out = _old_set_folder(tmp_path, sset, 1, [0, 1, 2])
    (out / "scene-00002" / "notes.txt").write_text("mine")
    assert main(["generate", str(sset.source), "--n", "1", "--seed", "2", "--out", str(out), "--workers", "1",
                 "--quiet"]) == 2  # another draw without --overwrite: refused, nothing touched
    assert (out / "scene-00001" / "manifest.json").is_file()
    doc = generate(sset, out, n=1, seed=2, workers=1, overwrite=True, progress=False)
    err = capsys.readouterr().err
    assert not (out / "scene-00001").exists()
    assert (out / "scene-00002" / "notes.txt").read_text() == "mine"
    assert not (out / "scene-00002" / "manifest.json").exists() and not list((out / "scene-00002").rglob("*.exr"))
    assert "scene-00002" in err and "notes.txt" in err and "scene-00001" not in err
    index = json.loads((out / INDEX).read_text())
    assert index["seed"] == 2 and index["n"] == 1 and [e["folder"] for e in index["scenes"]] == ["scene-00000"]
    assert doc["scenes"] == index["scenes"]
    alone = tmp_path / "alone"
    render_scene_dataset(sset.draw(0, scene_seed(2, 0)).spec, alone, progress=False, in_process=True)
    assert frames_bytes(out / "scene-00000") == frames_bytes(alone) and verify_dataset(out / "scene-00000").ok
    # a changed suite file is not the suite's to remove: its folder stays, named
    out2 = _old_set_folder(tmp_path / "b", sset, 1, [1])
    frame = min((out2 / "scene-00001").rglob("*.exr"))
    frame.write_bytes(frame.read_bytes() + b"x")
    assert remove_dropped_scenes(out2, {"scene-00001"}, stream=sys.stderr) == [out2 / "scene-00001"]
    assert frame.is_file() and str(frame.relative_to(out2)) in capsys.readouterr().err


def test_verify_of_a_generated_set_checks_every_listed_scene_and_names_a_damaged_one(tmp_path, capsys):
    """``vtcsuite verify SET`` (a folder with generate.json, no manifest): every listed scene read in full; a
    frame damaged in one scene makes it exit 3 naming that scene, the others still counted clean."""
    from vtcsuite.cli import main

    sset = load_scene_set(write(tmp_path, TINY))
    out = _old_set_folder(tmp_path, sset, 3, [0, 1])
    assert main(["verify", str(out)]) == 0
    assert "2/2 scene datasets verify cleanly" in capsys.readouterr().out
    frame = min((out / "scene-00001" / "frames").glob("*.exr"))
    data = bytearray(frame.read_bytes())
    data[-20] ^= 0xFF
    frame.write_bytes(bytes(data))
    assert main(["verify", str(out)]) == 3
    cap = capsys.readouterr()
    assert "damaged  scene-00001" in cap.out and "scene-00000" not in cap.out
    assert "1/2 scene datasets verify cleanly" in cap.err
    assert main(["verify", str(tmp_path)]) == 2  # neither a dataset nor a set: named
    assert "no generate.json" in capsys.readouterr().err


def test_a_set_moved_with_its_photographs_goes_on_where_it_was(tmp_path, capsys):
    """A set drawing the user's photographs (a glob beside the set file) is generated, then the project
    folder, set output inside, is moved: the set digest changes (it covers the resolved absolute paths), its
    place-free digest does not, so the rerun there is the same set. One note says so, every frame is kept,
    the scenes verify, and generate.json lists the datasets' own spec digests and the new set digest; a run
    after that there is the same set too."""
    import shutil

    from skimage.io import imsave

    proj = tmp_path / "proj"
    (proj / "photos").mkdir(parents=True)
    rng = np.random.default_rng(3)
    for name in ("a.png", "b.png"):
        imsave(proj / "photos" / name, (rng.random((40, 40)) * 255).astype(np.uint8), check_contrast=False)
    text = TINY.replace('texture = {choice = ["noise_b100", "checker"]}', 'texture = {files = "photos/*.png"}')
    write(proj, text)
    first = generate(load_scene_set(proj / "set.toml"), proj / "out", n=2, seed=4, workers=1, progress=False)
    assert first["run"]["rendered"] == 6
    moved = tmp_path / "elsewhere"
    shutil.move(str(proj), str(moved))
    sset = load_scene_set(moved / "set.toml")
    old = json.loads((moved / "out" / INDEX).read_text())
    assert old["set_digest"] != sset.digest and old["set_place_free_digest"] == sset.place_free_digest
    capsys.readouterr()
    doc = generate(sset, moved / "out", n=2, seed=4, workers=1, progress=False)
    assert "holds this set drawn with this seed at another place" in capsys.readouterr().err
    assert doc["run"]["rendered"] == 0 and doc["run"]["kept"] == 6
    index = json.loads((moved / "out" / INDEX).read_text())
    assert index["set_digest"] == sset.digest and index["status"] == "complete"
    for e in index["scenes"]:
        folder = moved / "out" / e["folder"]
        assert json.loads((folder / "manifest.json").read_text())["spec_digest"] == e["spec_digest"]
        assert verify_dataset(folder).clean
    # run again at the new place (its index now has the new set digest, the scenes their recorded paths): the same
    # set still, every frame kept; a new trial's finding (the second run was refused as another spec)
    again = generate(load_scene_set(moved / "set.toml"), moved / "out", n=2, seed=4, workers=1, progress=False)
    assert again["run"]["rendered"] == 0 and again["run"]["kept"] == 6
    runs = json.loads((moved / "out" / INDEX).read_text())["runs"]  # the first run's timing is kept
    assert [r["rendered"] for r in runs] == [6, 0, 0] and runs[0]["frames_per_s"] > 0 and runs[-1]["frames_per_s"] is None
    assert "were made at another place" in capsys.readouterr().err
    # another seed at the new place is still another draw, refused
    with pytest.raises(DatasetError, match="drawn with seed 4"):
        generate(sset, moved / "out", n=2, seed=5, workers=1, progress=False)


def test_the_disk_estimate_sums_each_channels_measured_bytes_over_each_scenes_channels():
    """A colour scene's R, G, B are estimated as the calibrated Y and its colour all-in-focus as aif.Y, the
    half-sample images of a split-halves Mitsuba scene as Y; each frame adds the header and its manifest share
    (a reviewer measured a colour frame at 3.8x a grey one where counting channels said 2.5x)."""
    from types import SimpleNamespace as NS

    from vtcsuite.experiments.generate import MANIFEST_BYTES_PER_FRAME, _disk_bytes

    cal = {"channel_bytes": {"Y": [100, 120], "depth.Z": [10], "coc_px": [6], "aif.Y": [90]},
           "frame_overhead_bytes": [40, 60]}

    def scene(channels, frames, renderer="reference", split=False):
        spec = NS(channels=lambda: list(channels), frame_ids=lambda: list(range(frames)),
                  render=NS(renderer=renderer, split_halves=split, spp=32))
        return NS(spec=spec)

    grey = scene(["Y", "depth.Z", "coc_px", "aif.Y"], 3)
    colour = scene(["Y", "R", "G", "B", "depth.Z", "coc_px", "aif.Y", "aif.R", "aif.G", "aif.B"], 2)
    halves = scene(["Y", "depth.Z", "coc_px", "aif.Y"], 1, renderer="mitsuba", split=True)
    head = 50 + MANIFEST_BYTES_PER_FRAME
    assert _disk_bytes([grey], cal) == int(3 * (head + 110 + 10 + 6 + 90))
    assert _disk_bytes([colour], cal) == int(2 * (head + 4 * 110 + 16 + 4 * 90))
    assert _disk_bytes([halves], cal) == int(head + 3 * 110 + 16 + 90)


def test_a_files_glob_keeps_every_image_format_the_loader_reads(tmp_path):
    """A reviewer's case: restricting globs to image files dropped .webp and .ppm, which the loader reads (a set
    of them then matched nothing)."""
    from PIL import Image

    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(1)
    for name in ("a.webp", "b.ppm", "c.png"):
        Image.fromarray((rng.random((32, 32, 3)) * 255).astype(np.uint8)).save(photos / name)
    (photos / "notes.txt").write_text("not an image")
    text = TINY.replace('texture = {choice = ["noise_b100", "checker"]}', 'texture = {files = "photos/*"}')
    sset = load_scene_set(write(tmp_path, text))
    assert [Path(f).name for f in sset.file_lists["scene.background.texture"]] == ["a.webp", "b.ppm", "c.png"]


def test_whether_a_texture_is_colour_is_known_once_per_file_content(tmp_path, monkeypatch):
    """The dry run and the checks ask it for every drawn scene: one decode per photograph, not one per scene."""
    from skimage.io import imsave

    import vtcsuite.scenes.textures as T

    p = tmp_path / "c.png"
    imsave(p, (np.random.default_rng(2).random((24, 24, 3)) * 255).astype(np.uint8), check_contrast=False)
    calls = []
    real = T.load_texture_rgb
    monkeypatch.setattr(T, "load_texture_rgb", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert T.texture_is_colour(str(p)) and T.texture_is_colour(str(p)) and len(calls) <= 1


def test_an_output_inside_a_generated_set_is_refused_but_its_own_scene_folders_are_not(tmp_path, capsys):
    """A folder below a set that `vtcsuite generate` made (its generate.json) would be read as part of the set (a
    training set walked it, a nested set's scenes were "left from an earlier generate"): refused, naming the set;
    the set's scene folders (listed, or named as generate names them, for a run that grows the set) are not, nor
    is anything below a user's own file called generate.json."""
    from vtcsuite.datasets import check_not_inside_dataset

    repo = Path(__file__).resolve().parents[1]
    sset = tmp_path / "set"
    sset.mkdir()
    (sset / "generate.json").write_text(json.dumps({"format": "vtcsuite-generate/1",
                                                    "scenes": [{"index": 0, "folder": "scene-00000"}]}))
    from vtcsuite.datasets import generating_set

    check_not_inside_dataset(sset / "scene-00000")  # listed
    for bad in ("newsub", "scene-00000/deeper", "shards/x", "scene-7", "scene-00007", "None"):
        with pytest.raises(DatasetError, match=r"lies inside the set of scenes .*generate made"):
            check_not_inside_dataset(sset / bad)
    with generating_set(sset):  # generate growing the set writes scene folders its index does not list yet
        check_not_inside_dataset(sset / "scene-00007")
        with pytest.raises(DatasetError, match=r"lies inside the set of scenes"):
            check_not_inside_dataset(sset / "newsub")
    with pytest.raises(DatasetError, match=r"lies inside the set of scenes"):
        check_not_inside_dataset(sset / "scene-00007")
    # the dry run refuses what the run would: a folder inside the set, a folder that holds a dataset
    assert main(["generate", str(write(tmp_path, TINY)), "--n", "1", "--out", str(sset / "newsub"), "--dry-run"]) == 2
    assert "lies inside the set of scenes" in capsys.readouterr().err
    (tmp_path / "ds").mkdir()
    from vtcsuite.datasets import FORMAT

    (tmp_path / "ds" / "manifest.json").write_text(json.dumps({"format": FORMAT, "frames": []}))  # a dataset's
    assert main(["generate", str(write(tmp_path, TINY)), "--n", "1", "--out", str(tmp_path / "ds"), "--dry-run"]) == 2
    assert "holds a dataset" in capsys.readouterr().err
    assert main(["render", str(repo / "scenes" / "paper.toml"), "--out", str(sset / "mine"), "--renderer", "reference",
                 "--textures", "checker", "--step-mm", "350", "--quiet"]) == 2
    assert "lies inside the set of scenes" in capsys.readouterr().err and not (sset / "mine").exists()
    mine = tmp_path / "user"
    mine.mkdir()
    (mine / "generate.json").write_text('{"what": "my own notes"}')
    check_not_inside_dataset(mine / "out")


def test_the_cli_shows_the_suites_own_warnings_as_one_line():
    """A warning the suite raises (a set folder holding scenes its generate.json does not list) reaches a CLI user
    as one `warning:` line, not as Python shows it (with a source line of the CLI); other warnings as Python does."""
    import io
    import warnings as W

    import vtcsuite.training as T
    from vtcsuite.cli import _warnings_shown_as_lines

    seen = []
    show = _warnings_shown_as_lines(lambda *a, **k: seen.append(a))
    out = io.StringIO()
    show(UserWarning("set: ignoring 6 scene dataset(s)\n  more"), UserWarning, T.__file__, 312, out)
    assert out.getvalue() == "warning: set: ignoring 6 scene dataset(s); more\n" and not seen
    show(W.WarningMessage("x", FutureWarning, "/elsewhere/lib.py", 3).message, FutureWarning, "/elsewhere/lib.py", 3,
         out)
    show(UserWarning("y"), UserWarning, "/elsewhere/lib.py", 4, out)
    assert [a[1] for a in seen] == [FutureWarning, UserWarning] and out.getvalue().count("\n") == 1
    # main() installs it for the command's length and puts Python's back after
    before = W.showwarning
    got = []

    def run(args):
        got.append(W.showwarning)
        return 0

    import vtcsuite.cli as C

    parser = C.build_parser(["verify", "x"])
    args = parser.parse_args(["verify", "x"])
    args._run = run
    real_parse = C.build_parser
    try:
        C.build_parser = lambda argv: type("P", (), {"parse_args": lambda self, a: args})()
        assert C.main(["verify", "x"]) == 0
    finally:
        C.build_parser = real_parse
    assert got and got[0] is not before and got[0].__name__ == "show" and W.showwarning is before


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # imageio's plugin probe of the text file named .jpg
def test_every_damaged_image_the_scenes_use_is_named_at_once(tmp_path):
    """Three photographs of which two are damaged (a truncated PNG, a text file named .jpg): the dry run and the
    run refuse them in one error naming both, in sorted order, before anything is written (a new user's trial
    learnt of them one per run)."""
    from PIL import Image

    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for name in ("a.png", "b.png", "c.png"):
        Image.fromarray((rng.random((40, 48, 3)) * 255).astype(np.uint8)).save(photos / name)
    data = (photos / "b.png").read_bytes()
    (photos / "b.png").write_bytes(data[: len(data) // 3])
    (photos / "a.jpg").write_text("not an image")
    spec = write(tmp_path, TINY.replace('texture = {choice = ["noise_b100", "checker"]}',
                                        'texture = {files = "photos"}'))
    sset = load_scene_set(spec)
    with pytest.raises(ValueError, match=r"set\.toml: 2 of the 4 image files the scenes use cannot be used: "
                                         r"texture file '.*a\.jpg' .*; texture file '.*b\.png' .*truncated"):
        dry_run(sset, n=8, seed=1, calibration_frames=0)
    out = tmp_path / "set"
    with pytest.raises(ValueError, match=r"2 of the 4 image files"):
        generate(sset, out, n=8, seed=1, workers=1, progress=False)
    assert not out.exists()


def test_the_disk_estimate_counts_the_image_files_each_scene_stores(tmp_path, monkeypatch):
    """Each scene dataset keeps a copy of every image file it uses (so that it needs no source file): the dry
    run's disk estimate adds them, per scene, to the frames' bytes (a new user's trial found them left out)."""
    from PIL import Image

    from vtcsuite.experiments import generate as G

    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(1)
    for k, name in enumerate(("a.png", "b.png")):
        Image.fromarray((rng.random((40 + 8 * k, 48, 3)) * 255).astype(np.uint8)).save(photos / name)
    monkeypatch.setattr(G, "calibrate", lambda scenes, *, frames, workers: {
        "seconds_per_frame": [1.0], "texture_s": 0.0, "startup_s": 0.0, "bytes_per_frame": [1000],
        "channel_bytes": {"Y": [500]}, "frame_overhead_bytes": [100], "how": "fake"})
    sset = load_scene_set(write(tmp_path, TINY.replace('texture = {choice = ["noise_b100", "checker"]}',
                                                       'texture = {files = "photos"}')))
    doc = G.dry_run(sset, n=6, seed=2)
    drawn = [sset.draw(i, scene_seed(2, i)).spec for i in range(6)]
    copies = sum(os.path.getsize(t) for s in drawn for t in set(s.texture_names()) if t.endswith(".png"))
    e = doc["estimate"]
    assert copies > 0 and e["texture_copy_bytes"] == copies
    assert e["bytes"] == G._disk_bytes(G.draw_scenes(sset, 2, range(6)), {
        "channel_bytes": {"Y": [500]}, "frame_overhead_bytes": [100]}) + copies
    assert "of it the scenes' copies of their image files" in G.format_dry_run(doc)


def test_a_users_file_in_a_set_folder_does_not_stop_its_next_runs_and_a_replacement_says_so(tmp_path, capsys):
    """notes.txt put into a set's folder: the same command runs again (keeping it), where it needed --overwrite
    each time; another seed is refused naming the set's, and with --overwrite replaced, saying so; the user's
    file is kept throughout (a new user's trial)."""
    spec = write(tmp_path, TINY)
    out = tmp_path / "set"
    run = ["generate", str(spec), "--out", str(out), "--workers", "1", "--quiet"]
    assert main(run + ["--seed", "1", "--n", "2"]) == 0
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(run + ["--seed", "1", "--n", "1"]) == 0  # a smaller --n: says the set stays the 2 it lists
    assert "holds 2 scenes of this set (--n 2); this run covers scenes 0-0 (--n 1)" in capsys.readouterr().err
    assert main(run + ["--seed", "2", "--n", "1"]) == 2
    assert "drawn with seed 1" in capsys.readouterr().err
    assert main(run + ["--seed", "2", "--n", "1", "--overwrite"]) == 0
    err = capsys.readouterr().err
    assert "the 2 scene(s) of set" in err and "drawn with seed 1" in err and "replaced by this run's (seed 2)" in err
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "generate.json").read_text())["seed"] == 2


def test_a_set_folder_of_another_draw_says_what_differs(tmp_path):
    """The refusal of a folder that holds another draw names what differs: an image file added to (or removed
    from) a `files` folder, the set file's content, the seed (a new user added a photograph and was told only
    that the digests differ)."""
    from PIL import Image

    from vtcsuite.experiments.generate import _what_changed

    photos = tmp_path / "photos"
    photos.mkdir()
    for name in ("a.png", "b.png"):
        Image.fromarray(np.full((32, 32, 3), 100, np.uint8)).save(photos / name)
    text = TINY.replace('texture = {choice = ["noise_b100", "checker"]}', 'texture = {files = "photos"}')
    before = load_scene_set(write(tmp_path, text))
    previous = {"seed": 3, "set_text_digest": before.text_digest, "set_files": before.place_free_files}
    assert _what_changed(previous, before, 3) == ""
    Image.fromarray(np.full((32, 32, 3), 50, np.uint8)).save(photos / "c.png")
    (photos / "a.png").unlink()
    now = load_scene_set(write(tmp_path, text))
    why = _what_changed(previous, now, 4)
    assert why.startswith("; what differs: the seed (3 there, 4 here)")
    assert "added './photos/c.png'" in why and "removed './photos/a.png'" in why
    assert "content" not in why
    other = load_scene_set(write(tmp_path, text.replace("[3.0, 6.0]", "[3.0, 7.0]")))
    assert "the set file's content" in _what_changed(previous, other, 3)
    assert _what_changed({"seed": 3}, other, 3) == ""  # a record without them: nothing claimed

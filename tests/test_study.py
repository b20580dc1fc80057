"""Studies (:mod:`vtcsuite.scenes.study`, :mod:`vtcsuite.experiments.study`): the spec and its
expansion, the validity map on synthetic analyses, and studies rendered on a local Dask cluster,
whose pixels must equal a serial ``render_dataset`` of the same point's spec, bit for bit, also
after an interrupt, a SIGKILL of a worker (Dask reschedules the frame) and a SIGKILL of the client
(the rerun resumes).

Every test that starts processes ends them all: the cluster is closed by the code under test (and
``no_children_left`` fails a leaked worker); a client run as a subprocess runs in its own session,
which is checked empty after the kill and killed in a ``finally``.
"""

import copy
import itertools
import json
import multiprocessing
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.cli import main
from vtcsuite.datasets import read_exr, read_manifest, verify_dataset
from vtcsuite.errors import SpecError
from vtcsuite.experiments.study import (
    KILL_WORKER_ONCE_ENV,
    dask_cluster,
    render_study,
    run_study,
    validity_map,
    validity_summary,
)
from vtcsuite.render.job import render_dataset
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.study import load_study, parse_study

REPO = Path(__file__).resolve().parents[1]

#: A tiny study: 2 textures x 1 aperture, 32 px, 3 frames each; the reference renderer.
TINY = {"name": "tiny", "base": "paper",
        "overrides": {"trajectory": {"step_mm": 200.0, "stop_mm": 500.0}, "iqm": {"Lc": 1, "Lr": 1},
                      "render": {"renderer": "reference"}},
        "grid": {"textures": ["checker", "noise_b100"], "aperture_radius_mm": [8.0], "resolution_px": [32]}}


def tiny(**changes):
    d = copy.deepcopy(TINY)
    for k, v in changes.items():
        d[k] = v
    return parse_study(d, source="tiny.toml")


def children_of(pid):
    """Live (non-zombie) processes whose parent is ``pid`` (multiprocessing's resource tracker,
    which ends with its parent, not counted)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        state, ppid = stat[stat.rindex(")") + 2:].split()[:2]
        if int(ppid) == pid and state != "Z" and b"resource_tracker" not in cmd:
            found.append(int(d.name))
    return found


def session_left(sid, wait_s: float = 20.0) -> list:
    """The live processes of session ``sid`` once they are gone or ``wait_s`` has passed (a stopped job's workers
    take a moment to end)."""
    t_end = time.monotonic() + wait_s
    while session_members(sid) and time.monotonic() < t_end:
        time.sleep(0.2)
    return session_members(sid)


def kill_session(sid) -> None:
    """SIGKILL every process of session ``sid`` still alive (a test's clean-up, whatever it asserted)."""
    try:
        os.killpg(sid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def session_members(sid):
    """Live processes of session ``sid``."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[3]) == sid and fields[0] != "Z":
            found.append(int(d.name))
    return found


def no_children_left(timeout_s=20.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while True:
        if multiprocessing.active_children() == [] and children_of(os.getpid()) == []:
            return True
        if time.monotonic() > t_end:
            return False
        time.sleep(0.1)


def frames_bytes(folder: Path) -> dict:
    """Every frame's channels (``Y``, and the halves where the frames have them) as bytes, by path."""
    halves = read_manifest(folder)["spec"]["render"]["renderer"] == "mitsuba"
    chans = ("Y", "Y_a", "Y_b") if halves else ("Y",)
    out = {}
    for p in sorted((folder / "frames").rglob("*.exr")):
        arrays = read_exr(p, channels=chans)[0]
        arrays = arrays if isinstance(arrays, dict) else {"Y": arrays}
        out[str(p.relative_to(folder))] = {c: arrays[c].tobytes() for c in chans}
    return out


def serial_frames(plan, tmp: Path) -> dict:
    """Each point rendered serially by ``render_dataset`` (the engine's own pool or this process)."""
    out = {}
    for p in plan.points:
        render_dataset(p.spec, tmp / p.slug, progress=False, workers=1)
        out[p.slug] = frames_bytes(tmp / p.slug)
    return out


# -- the spec -------------------------------------------------------------------------------------
@pytest.mark.parametrize("change, message", [
    ({"bogus": 1}, "tiny.toml: unknown key 'bogus' = 1"),
    ({"grid": {"textures": []}}, "tiny.toml: grid.textures must be a non-empty list of strings, got []"),
    ({"grid": {"seeds": [1, 1]}}, "tiny.toml: grid.seeds must not repeat a value (1 appears twice), got [1, 1]"),
    ({"grid": {"seeds": [-1]}}, "tiny.toml: grid.seeds[0] must be in [0, 2147483648), got -1"),
    ({"grid": {"aperture_radius_mm": [8.0, 0.0]}}, "tiny.toml: grid.aperture_radius_mm[1] must be > 0, got 0.0"),
    ({"grid": {"renderer": ["blender"]}}, "grid.renderer[0] must be one of mitsuba, reference, got 'blender'"),
    ({"grid": {"colour": [1]}}, "tiny.toml: unknown key grid.colour = [1]"),
    ({"study": {"analysis": "yes"}}, "tiny.toml: study.analysis must be a boolean, got 'yes'"),
    ({"base": "ttc_poster"}, "tiny.toml: base = 'ttc_poster' (scenes/ttc_poster.toml) is a sequence spec"),
    ({"base": "dfd_slanted"}, "tiny.toml: grid.textures is an axis of a defocus base; base = 'dfd_slanted' is a scene "
                              "spec, whose textures is a scene key: give it in [grid.keys] (background.texture"),
    ({"base": "no_such_spec"}, "tiny.toml: base = 'no_such_spec': spec file 'no_such_spec' does not exist"),
    ({"overrides": {"trajectory": {"stepmm": 3.0}}}, "unknown override 'trajectory.stepmm'"),
    ({"overrides": {"render": {"seed": 3}}, "grid": {"seeds": [1]}},
     "tiny.toml: overrides.render.seed = 3 is also set by the grid axis grid.seeds"),
    # a point whose own spec is invalid: R0 beyond the path's start
    ({"grid": {"focus_distance_mm": [200.0, 1000.0]}},
     ("tiny.toml: grid point R0=1000: scenes/paper.toml (with overrides: ")),
    ({"grid": {"focus_distance_mm": [200.0, 1000.0]}},
     "camera.focus_distance_mm=1000.0): trajectory.start_mm = 900.0 must be > camera.focus_distance_mm = 1000.0"),
    ({"grid": {"textures": ["pebbles", "no_such_texture"]}}, "tiny.toml: grid point tex=no_such_texture: "),
])
def test_bad_study_names_the_key_and_value(change, message):
    with pytest.raises(SpecError) as e:
        tiny(**change)
    assert message in str(e.value), str(e.value)


def test_expansion_is_the_grid_product_with_stable_ids():
    """study_small: 3 x 2 x 1 x 2 x 2 points in axis order, each point's spec the base with its overrides
    applied one by one (an independent route through ``with_overrides``), ids naming every axis."""
    plan = load_study("study_small")
    g = plan.study.grid
    combos = list(itertools.product(g.textures, g.aperture_radius_mm, g.resolution_px, g.seeds, g.renderer))
    assert len(plan.points) == len(combos) == 24
    base = load_spec("paper").with_overrides({"trajectory.step_mm": 25.0, "trajectory.stop_mm": 250.0, "iqm.Lc": 2,
                                              "iqm.Lr": 2, "render.spp": 32})
    for p, (tex, a, w, seed, ren) in zip(plan.points, combos):
        assert p.id == f"tex={tex},a={a:g},res={w},seed={seed},ren={ren}"
        assert p.slug == f"tex-{tex}_a-{a:g}_res-{w}_seed-{seed}_ren-{ren}"
        want = base.with_overrides(textures=[tex]).with_overrides(aperture_radius_mm=a).with_overrides(
            resolution=w).with_overrides(seed=seed).with_overrides(renderer=ren)
        assert p.spec.digest == want.digest
        assert (p.spec.textures, p.spec.aperture_radius_mm, p.spec.width_px, p.spec.data["render"]["seed"]) == \
            ([tex], a, w, seed)
    assert len({p.slug for p in plan.points}) == 24
    assert load_study("study_small").digest == plan.digest  # stable
    assert tiny().digest != tiny(grid={**TINY["grid"], "resolution_px": [40]}).digest


# -- the validity map on synthetic analyses ------------------------------------------------------
def _analysis(aperture, ratios, b, R, eval_range):
    ratios, b, R = (np.asarray(x, float) for x in (ratios, b, R))
    sel = (R >= eval_range[0]) & (R <= eval_range[1])
    return {"config": {"eval_range_mm": eval_range, "aperture_radius_mm": aperture, "focus_distance_mm": 200.0,
                       "resolution_px": [96, 96], "renderer": "reference", "spp": 0},
            "textures": {"checker": {
                "beta": 2.0, "iqm_source": "raw", "range_mm": R, "blur_to_offset": b, "vtc_theory": np.ones_like(R),
                "vtc_measured": ratios,
                "metrics": {"n_frames": int(sel.sum()), "vtc_ratio_median": float(np.median(ratios[sel])),
                            "vtc_ratio_median_abs_err": float(np.median(np.abs(ratios[sel] - 1))),
                            "vtc_ratio_p90_abs_err": float(np.percentile(np.abs(ratios[sel] - 1), 90)),
                            "vtc_valid_range_mm": None, "link_expected_fraction": 0.5}}}}


def test_validity_map_and_its_summary_over_seeds():
    R = [900.0, 700.0, 500.0, 300.0]
    points = [{"id": f"a={a},seed={s}", "slug": f"a{a}s{s}", "values": {"aperture_radius_mm": a, "seeds": s}}
              for a in (4.0, 8.0) for s in (1, 2)]
    ratios = {"a4.0s1": [0.5, 0.6, 0.7, 5.0], "a4.0s2": [0.7, 0.8, 0.9, 5.0],
              "a8.0s1": [0.9, 1.0, 1.3, 5.0], "a8.0s2": [1.1, 1.0, 0.95, 5.0]}
    analyses = {p["slug"]: _analysis(p["values"]["aperture_radius_mm"], ratios[p["slug"]],
                                     [3.0, 2.0, 1.0, 0.2], R, [500.0, 900.0]) for p in points}
    rows = validity_map(points, analyses)
    assert [r["point"] for r in rows] == [p["id"] for p in points]
    for r in rows:
        x = np.array(ratios[r["slug"]][:3])  # the frames in [500, 900] mm
        assert r["vtc_ratio_median"] == pytest.approx(np.median(x))
        assert r["abs_err_median"] == pytest.approx(np.median(np.abs(x - 1)))
        assert (r["b_min"], r["b_median"], r["b_max"]) == (1.0, 2.0, 3.0)
        assert (r["eval_lo_mm"], r["eval_hi_mm"], r["seed"]) == (500.0, 900.0, int(r["slug"][-1]))
    summary = validity_summary(rows)
    assert [(s["texture"], s["aperture_radius_mm"], s["points"]) for s in summary] == [("checker", 4.0, 2),
                                                                                        ("checker", 8.0, 2)]
    by_a = {s["aperture_radius_mm"]: s for s in summary}
    # a = 4: per-seed medians |0.6 - 1| = 0.4 and |0.8 - 1| = 0.2 -> median 0.3; a = 8: 0.1 and 0.05
    assert by_a[4.0]["abs_err_median"] == pytest.approx(0.3) and by_a[4.0]["holds"] is False
    assert by_a[8.0]["abs_err_median"] == pytest.approx(0.075) and by_a[8.0]["holds"] is True
    assert (by_a[4.0]["abs_err_min"], by_a[4.0]["abs_err_max"]) == pytest.approx((0.2, 0.4))


# -- studies on a local cluster -------------------------------------------------------------------
def test_tiny_study_on_a_one_worker_cluster_interrupted_resumed_and_serial_identical(tmp_path):
    """The reference renderer on a 1-worker LocalCluster (:func:`dask_cluster`, used through its
    scheduler address, as ``--scheduler`` does): a study interrupted after 2 committed frames (its
    pending frames cancelled, the cluster's worker left running and idle, committed frames kept),
    resumed to the end with the analysis and the validity map, every frame bit-identical to
    ``render_dataset`` in this process; a third run starts no cluster and keeps every frame; no
    worker process is left once the cluster is closed."""
    plan = tiny()
    out = tmp_path / "study"

    def interrupt(point, task, entry):
        if sum(1 for _ in (out / "datasets").rglob("*.exr")) >= 2:
            raise KeyboardInterrupt

    with dask_cluster(workers=1) as (client, n):
        assert n == 1 and len(children_of(os.getpid())) == 1
        address = client.scheduler.address
        with pytest.raises(KeyboardInterrupt):
            render_study(plan, out, scheduler=address, progress=False, on_frame_committed=interrupt)
        t_end = time.monotonic() + 10
        while any(client.processing().values()) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert not any(client.processing().values()) and len(client.nthreads()) == 1  # cancelled, worker alive
        kept = sum(len(read_manifest(out / "datasets" / p.slug)["frames"]) for p in plan.points
                   if (out / "datasets" / p.slug / "manifest.json").is_file())
        assert 2 <= kept < 6
        doc = run_study(plan, out, scheduler=address, progress=False)
    assert no_children_left()
    t = doc["timing"]
    assert (t["frames_kept"], t["frames_rendered"], t["total_frames"], t["workers"]) == (kept, 6 - kept, 6, 1)
    serial = serial_frames(plan, tmp_path / "serial")
    for p in plan.points:
        d = out / "datasets" / p.slug
        assert verify_dataset(d).clean
        assert frames_bytes(d) == serial[p.slug] and len(serial[p.slug]) == 3
    assert (out / "README.md").is_file() and (out / "index.html").is_file()
    assert (out / "figures" / "validity_heatmap.png").is_file() and (out / "figures" / "ratio_vs_blur.png").is_file()
    lines = (out / "validity_map.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 and lines[0].startswith("point,slug,texture")
    again = run_study(plan, out, workers=1, progress=False, analysis=False)
    assert (again["timing"]["frames_rendered"], again["timing"]["frames_kept"], again["timing"]["workers"]) == (0, 6, 0)
    assert no_children_left()


def test_cli_bad_study_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('name = "s"\nbase = "paper"\n[grid]\nseeds = []\n')
    assert main(["study", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{spec}: grid.seeds must be a non-empty list of integers, got []" in err
    assert not (tmp_path / "o").exists()
    spec.write_text('name = "s"\nbase = "paper"\n[grid]\nfocus_distance_mm = [950.0]\n')
    assert main(["study", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "grid point R0=950: " in capsys.readouterr().err and not (tmp_path / "o").exists()


# -- Mitsuba, and SIGKILLs (slow) -----------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.mitsuba
def test_mitsuba_study_on_two_workers_with_a_killed_worker_is_bit_identical(tmp_path, mitsuba_variant, monkeypatch):
    """Mitsuba at 32 px, 2 x 4 spp: the study on a 2-worker cluster, one worker SIGKILLed at its
    first frame (Dask reschedules it), equals the engine's own single-threaded pool, byte for byte
    (Y and both halves)."""
    plan = tiny(overrides={**TINY["overrides"], "render": {"renderer": "mitsuba", "spp": 8,
                                                           "variant": mitsuba_variant}})
    marker = tmp_path / "killed-once"
    monkeypatch.setenv(KILL_WORKER_ONCE_ENV, str(marker))
    run_study(plan, tmp_path / "study", workers=2, progress=False, analysis=False)
    assert marker.exists() and no_children_left()
    monkeypatch.delenv(KILL_WORKER_ONCE_ENV)
    serial = serial_frames(plan, tmp_path / "serial")
    for p in plan.points:
        got = frames_bytes(tmp_path / "study" / "datasets" / p.slug)
        assert got == serial[p.slug] and len(got) == 3


@pytest.mark.slow
def test_client_sigkill_then_rerun_resumes_with_identical_pixels_and_no_process_left(tmp_path):
    """`vtcsuite study` SIGKILLed after its 2nd committed frame: its workers end with it (nothing
    of its session stays alive), and the rerun resumes to frames identical to a serial render."""
    spec = tmp_path / "tiny.toml"
    spec.write_text('name = "tiny"\nbase = "paper"\n[overrides]\ntrajectory.step_mm = 200.0\n'
                    'trajectory.stop_mm = 500.0\niqm.Lc = 1\niqm.Lr = 1\nrender.renderer = "reference"\n'
                    '[grid]\ntextures = ["checker", "noise_b100"]\naperture_radius_mm = [8.0]\nresolution_px = [32]\n')
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "vtcsuite", "study", str(spec), "--out", str(out), "--workers", "1", "--quiet"]
    env = {**os.environ, "VTCSUITE_TEST_KILL_AFTER": "2"}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.communicate(timeout=240)
        assert proc.returncode == -signal.SIGKILL
        assert session_left(proc.pid) == []
    finally:
        kill_session(proc.pid)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    plan = load_study(spec)
    serial = serial_frames(plan, tmp_path / "serial")
    doc = json.loads((out / "study.json").read_text())
    assert doc["timing"]["frames_kept"] >= 2 and doc["timing"]["frames_rendered"] <= 4
    for p in plan.points:
        assert frames_bytes(out / "datasets" / p.slug) == serial[p.slug]


# -- studies of scene specs -----------------------------------------------------------------------
SCENE_BASE = """name = "tiny_scene"
kind = "scene"
[camera]
resolution_px = [32, 32]
fov_x_deg = 30.0
aperture_radius_mm = 8.0
focus_distance_mm = 200.0
[background]
texture = "noise_b100"
distance_mm = 600.0
[render]
renderer = "reference"
[iqm]
Lc = 1
Lr = 1
grid = [1, 1]
"""


def test_a_scene_base_expands_grid_keys_into_scene_specs_named_by_key():
    """[grid.keys] sets any dotted key of a scene base (``occluders.N.key``: the N-th occluder), quoted or
    written as TOML tables; the ids name the keys, list values joined by '+'; named axes map onto the scene's
    keys; analysis is off (the validity map is the defocus cue's)."""
    plan = parse_study({"name": "occ", "base": "dfd_occlusion",
                        "grid": {"seeds": [1, 2],
                                 "keys": {"occluders.0.distance_mm": [240.0, 300.0],
                                          "background": {"slant_deg": [[0.0, 0.0], [0.0, 20.0]]}}}},
                       source="occ.toml", study_dir=REPO / "scenes")
    assert plan.is_scene and not plan.analysis and len(plan.points) == 8
    p = plan.points[-1]
    assert p.id == "seed=2,occluders.0.distance_mm=300,background.slant_deg=0+20"
    assert p.slug == "seed-2_occluders.0.distance_mm-300_background.slant_deg-0+20"
    assert p.spec.kind == "scene" and p.spec.render.seed == 2
    assert p.spec.occluders[0].distance_mm == 300.0 and list(p.spec.background.slant_deg) == [0.0, 20.0]
    assert len({q.spec.digest for q in plan.points}) == 8


@pytest.mark.parametrize("grid, message", [
    ({"textures": ["grass"]}, "grid.textures is an axis of a defocus base; base = 'dfd_occlusion' is a scene spec"),
    ({"resolution_px": [64]}, "in [grid.keys] (camera.resolution_px)"),
    ({"keys": {"occluders.3.distance_mm": [300.0]}}, "occluders holds 1 table(s) (indexes 0 to 0), no table 3"),
    ({"keys": {"occluders.0.depth_mm": [300.0]}}, "unknown override 'occluders.0.depth_mm'"),
    ({"keys": {"camera.aperture_radius_mm": [4.0]}, "aperture_radius_mm": [8.0]},
     "grid.keys.camera.aperture_radius_mm is also set by the grid axis grid.aperture_radius_mm"),
    ({"keys": {"background.distance_mm": []}},
     "grid.keys must be a table of spec keys, each a non-empty list of values, got {'background.distance_mm': []}"),
    ({"keys": {"occluders.0.distance_mm": [900.0]}}, "grid point occluders.0.distance_mm=900"),
])
def test_a_bad_scene_grid_names_the_key_and_value(grid, message):
    with pytest.raises(SpecError, match=re.escape(message)):
        parse_study({"name": "occ", "base": "dfd_occlusion", "grid": grid}, source="occ.toml",
                    study_dir=REPO / "scenes")


def test_a_scene_set_base_is_refused_with_the_command_that_takes_it():
    with pytest.raises(SpecError, match=r"is a scene_set spec .* \(a random set of scenes: `vtcsuite generate`\)"):
        parse_study({"name": "x", "base": "dfd_random", "grid": {"seeds": [1]}}, source="x.toml",
                    study_dir=REPO / "scenes")


def test_scene_study_on_one_pool_matches_each_scene_rendered_alone(tmp_path):
    """A 2 x 2 study of a scene spec (grid.keys over the background's distance, the aperture axis) on a
    1-worker LocalCluster: one scene dataset per point, each verifying clean and frame for frame
    byte-identical to render_scene_dataset of the point's spec alone; study.json says why no analysis
    ran; a rerun keeps every frame and starts no cluster."""
    from vtcsuite.render.scene import render_scene_dataset

    (tmp_path / "base.toml").write_text(SCENE_BASE)
    (tmp_path / "grid.toml").write_text('name = "sg"\nbase = "base.toml"\n[grid]\naperture_radius_mm = [4.0, 8.0]\n'
                                        '[grid.keys]\n"background.distance_mm" = [400.0, 600.0]\n')
    plan = load_study(tmp_path / "grid.toml")
    assert [p.id for p in plan.points] == ["a=4,background.distance_mm=400", "a=4,background.distance_mm=600",
                                           "a=8,background.distance_mm=400", "a=8,background.distance_mm=600"]
    out = tmp_path / "study"
    doc = run_study(plan, out, workers=1, progress=False)
    assert no_children_left()
    assert doc["status"] == "rendered" and "scene datasets" in doc["analysis"] and "readme" not in doc
    assert doc["timing"]["frames_rendered"] == doc["timing"]["total_frames"] == 4
    for p in plan.points:
        d = out / "datasets" / p.slug
        assert verify_dataset(d).clean
        alone = tmp_path / "alone" / p.slug
        render_scene_dataset(p.spec, alone, progress=False, in_process=True)
        got = [(e["path"], e["sha256"]) for e in read_manifest(d)["frames"]]
        assert got == [(e["path"], e["sha256"]) for e in read_manifest(alone)["frames"]] and len(got) == 1
        m = read_manifest(d)["spec"]
        assert m["background"]["distance_mm"] == p.values["background.distance_mm"]
        assert m["camera"]["aperture_radius_mm"] == p.values["aperture_radius_mm"]
    again = run_study(plan, out, workers=1, progress=False)
    assert (again["timing"]["frames_rendered"], again["timing"]["frames_kept"], again["timing"]["workers"]) == (0, 4, 0)


def test_scene_study_spellings_and_values_that_collide():
    """[overrides] takes ``occluders.0.distance_mm`` quoted or as nested TOML tables, alike; a TOML date in
    [grid.keys] is a SpecError naming the point (not a TypeError from inside validation); 600 and 600.0 in one
    axis share a folder name, refused with the reason."""
    import datetime

    def plan(**kw):
        return parse_study({"name": "occ", "base": "dfd_occlusion", **kw}, source="occ.toml",
                           study_dir=REPO / "scenes")

    quoted = plan(overrides={"occluders.0.distance_mm": 300.0}, grid={"seeds": [1]})
    nested = plan(overrides={"occluders": {"0": {"distance_mm": 300.0}}}, grid={"seeds": [1]})
    assert quoted.points[0].spec.digest == nested.points[0].spec.digest
    assert quoted.points[0].spec.occluders[0].distance_mm == 300.0
    with pytest.raises(SpecError, match=r"grid point background\.distance_mm=1979-05-27"):
        plan(grid={"keys": {"background.distance_mm": [datetime.date(1979, 5, 27)]}})
    with pytest.raises(SpecError, match=re.escape("two values that print alike, such as 1 and 1.0")):
        plan(grid={"keys": {"background.distance_mm": [600, 600.0]}})


@pytest.mark.parametrize("options, named", [(["--method", "local_poly"], "--method"), (["--measure", "iqm"], "--measure"),
                                            (["--method", "local_poly", "--measure", "iqm"], "--method and --measure")])
def test_a_scene_study_refuses_the_analysis_options_it_would_ignore(tmp_path, capsys, options, named):
    """A study of scene specs is rendered, not analysed: --method and --measure would be silently ignored, so
    they are refused before anything is written (exit 2, naming the options and the study)."""
    (tmp_path / "base.toml").write_text(SCENE_BASE)
    (tmp_path / "grid.toml").write_text('name = "sg"\nbase = "base.toml"\n[grid.keys]\n'
                                        '"background.distance_mm" = [400.0, 600.0]\n')
    out = tmp_path / "study"
    assert main(["study", str(tmp_path / "grid.toml"), "--out", str(out), "--quiet", *options]) == 2
    err = capsys.readouterr().err
    assert f"{named} choose how a defocus study's points are analysed" in err and "grid.toml" in err
    assert not out.exists()


def test_frames_kept_after_a_kill_count_the_journal(tmp_path):
    """A point dataset left by a killed run lists its last frames only in its journal (beyond the last manifest
    checkpoint): the study's count of frames kept includes them, as the resume keeps them; a damaged journal
    counts none of its frames (the resume would refuse it)."""
    from vtcsuite.datasets import JOURNAL, JOURNAL_FORMAT, _journal_line, write_manifest
    from vtcsuite.experiments.study import _frames_done

    spec = load_spec("paper").with_overrides({"iqm.window_fraction": 0.5}, resolution=32, step_mm=200.0,
                                             textures=["checker"], renderer="reference")
    folder = tmp_path / "point"
    render_dataset(spec, folder, progress=False)
    m = read_manifest(folder)
    frames = m["frames"]
    assert len(frames) >= 3 and _frames_done(folder, spec) == len(frames)
    # the state a SIGKILL after the journal's lines leaves: the manifest at its first checkpoint, the rest journalled
    write_manifest(folder, {**m, "frames": frames[:1]})
    lines = [_journal_line("header", {"format": JOURNAL_FORMAT, "spec_digest": m["spec_digest"]})]
    lines += [_journal_line("entry", e) for e in frames[1:]]
    (folder / JOURNAL).write_bytes(b"".join(lines))
    assert _frames_done(folder, spec) == len(frames)
    (folder / JOURNAL).write_bytes(b"".join(lines[:1]) + b'{"entry": {}, "sha256": "0"}\n')
    assert _frames_done(folder, spec) == 1

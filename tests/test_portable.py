"""Portable datasets: file textures stored inside the dataset, relative paths against the spec's folder,
the per-machine cache of library textures.

The references are independent routes: the frames and analysis of the same dataset before its source image
was deleted (or the folder moved), the generator called directly for the cache, SHA-256 of the bytes.
"""

import hashlib
import json
import os
import shutil

import numpy as np
import pytest
import skimage.io

from vtcsuite.analysis.pipeline import analyze_dataset
from vtcsuite.datasets import verify_dataset
from vtcsuite.errors import SpecError
from vtcsuite.reader import open_frames
from vtcsuite.render.job import render_dataset
from vtcsuite.scenes import textures as T
from vtcsuite.scenes.spec import load_spec, parse_spec
from vtcsuite.scenes.texture_store import INDEX, TEXTURES_DIR

SPEC = """name = "portable"
[camera]
resolution_px = [96, 96]
fov_x_deg = 30.0
aperture_radius_mm = 8.0
focus_distance_mm = 200.0
[target]
textures = [{textures}]
[trajectory]
start_mm = 700.0
stop_mm = 500.0
step_mm = 100.0
speed_mm_s = 100.0
[render]
renderer = "reference"
"""


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Never the user's real cache."""
    monkeypatch.setenv(T.CACHE_ENV, str(tmp_path / "cache"))


def _png(path, seed=1, n=96):
    rng = np.random.default_rng(seed)
    img = (np.clip(0.5 + 0.2 * rng.standard_normal((n, n)), 0, 1) * 255).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    skimage.io.imsave(str(path), img, check_contrast=False)
    return path


def _project(tmp_path, textures='"img/tex.png"'):
    """A user's folder: a spec naming its image relative to the spec's own folder."""
    proj = tmp_path / "proj"
    _png(proj / "img" / "tex.png")
    (proj / "spec.toml").write_text(SPEC.format(textures=textures))
    return proj


def _frames(root):
    r = open_frames(root)
    return np.stack([s["Y"] for s in r])


def _numbers(analysis):
    """The analysis's numbers per texture, as lists (compared exactly)."""
    return {t: {k: np.asarray(e[k], dtype=float).tolist() for k in ("iqm", "iqm_raw", "beta", "range_mm",
                                                                      "blur_radius_px")}
            for t, e in analysis["textures"].items()}


def _render(tmp_path, monkeypatch):
    proj = _project(tmp_path)
    monkeypatch.chdir(tmp_path)  # not the spec's folder
    spec = load_spec(proj / "spec.toml")
    ds = tmp_path / "ds"
    render_dataset(spec, ds, progress=False)
    return proj, spec, ds


def test_dataset_stores_its_texture_and_survives_a_deleted_source_and_a_move(tmp_path, monkeypatch):
    proj, spec, ds = _render(tmp_path, monkeypatch)
    name = spec.textures[0]
    src = proj / "img" / "tex.png"
    sha = hashlib.sha256(src.read_bytes()).hexdigest()
    stored = ds / TEXTURES_DIR / f"{sha}.png"
    assert stored.read_bytes() == src.read_bytes()
    index = json.loads((ds / TEXTURES_DIR / INDEX).read_text())["textures"]
    assert index == {name: {"sha256": sha, "file": f"{TEXTURES_DIR}/{sha}.png"}}
    inventory = (ds / ".vtcsuite-inventory.jsonl").read_text()
    assert f"{TEXTURES_DIR}/{sha}.png" in inventory  # the suite knows it wrote it
    assert verify_dataset(ds).ok
    Y0, a0 = _frames(ds), _numbers(analyze_dataset(ds, write=False))

    src.unlink()  # the source image gone
    r = verify_dataset(ds)
    assert r.ok and r.clean, r.lines()
    assert np.array_equal(_frames(ds), Y0)
    assert _numbers(analyze_dataset(ds, write=False)) == a0

    _png(src, seed=7)  # a different image at the source path: the dataset still means its own
    assert verify_dataset(ds).ok
    assert _numbers(analyze_dataset(ds, write=False)) == a0
    src.unlink()

    moved = tmp_path / "elsewhere" / "ds"
    moved.parent.mkdir()
    shutil.move(str(ds), str(moved))
    monkeypatch.chdir(moved.parent)
    r = verify_dataset(moved)
    assert r.ok and r.clean, r.lines()
    assert np.array_equal(_frames(moved), Y0)
    assert _numbers(analyze_dataset(moved, write=False)) == a0


def test_an_altered_stored_copy_is_a_verify_error_naming_it(tmp_path, monkeypatch):
    _, _, ds = _render(tmp_path, monkeypatch)
    (stored,) = [p for p in (ds / TEXTURES_DIR).iterdir() if p.name != INDEX]
    _png(stored, seed=3)  # same size and format, other content
    r = verify_dataset(ds)
    assert not r.ok
    assert any(str(stored) in line and "altered" in line for line in r.problems), r.problems
    stored.unlink()
    r = verify_dataset(ds)  # the source is still there, but the dataset's own copy is missing
    assert not r.ok and any(str(stored) in line and "missing" in line for line in r.problems), r.problems


def test_a_dataset_from_before_the_store_says_why_its_source_is_needed(tmp_path, monkeypatch):
    proj, _, ds = _render(tmp_path, monkeypatch)
    shutil.rmtree(ds / TEXTURES_DIR)  # as written before datasets kept their textures
    assert verify_dataset(ds).ok  # the source is there: as before
    (proj / "img" / "tex.png").unlink()
    r = verify_dataset(ds)  # a failed verify with the reason, not a FileNotFoundError
    assert not r.ok
    assert any("no textures/ folder" in line and "source file" in line for line in r.problems), r.problems


def test_many_files_in_one_dataset_and_one_file_in_many_datasets(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    paths = [_png(tmp_path / "imgs" / f"t{i}.png", seed=10 + i) for i in range(4)]
    spec_a = parse_spec({**_dict_spec(), "target": {"textures": [str(p) for p in paths]}}).check_textures()
    spec_b = parse_spec({**_dict_spec(), "target": {"textures": [str(paths[0])]}}).check_textures()
    render_dataset(spec_a, tmp_path / "a", progress=False)
    render_dataset(spec_b, tmp_path / "b", progress=False)
    files_a = sorted(p.name for p in (tmp_path / "a" / TEXTURES_DIR).iterdir() if p.name != INDEX)
    files_b = sorted(p.name for p in (tmp_path / "b" / TEXTURES_DIR).iterdir() if p.name != INDEX)
    assert files_a == sorted(hashlib.sha256(p.read_bytes()).hexdigest() + ".png" for p in paths)
    assert files_b == [hashlib.sha256(paths[0].read_bytes()).hexdigest() + ".png"]  # its own copy
    for p in paths:
        p.unlink()
    assert verify_dataset(tmp_path / "a").ok and verify_dataset(tmp_path / "b").ok


def _dict_spec():
    import tomllib

    return tomllib.loads(SPEC.format(textures='"brick"'))


def test_relative_texture_paths_resolve_against_the_spec_folder(tmp_path, monkeypatch):
    proj = _project(tmp_path)
    other = tmp_path / "somewhere" / "else"
    other.mkdir(parents=True)
    monkeypatch.chdir(other)
    spec = load_spec(proj / "spec.toml")
    assert spec.textures == [str(proj / "img" / "tex.png")]
    assert T.load_texture_image(spec.textures[0]).shape == (96, 96)
    # the same spec read through a relative spec path from yet another folder means the same file
    monkeypatch.chdir(tmp_path)
    assert load_spec(os.path.join("proj", "spec.toml")).digest == spec.digest
    # a missing one: the key, the path as written and where it looked
    (proj / "spec2.toml").write_text(SPEC.format(textures='"brick", "img/nope.png"'))
    with pytest.raises(SpecError) as e:
        load_spec(proj / "spec2.toml")
    msg = str(e.value)
    assert "target.textures[1]" in msg and "'img/nope.png'" in msg and str(proj / "img" / "nope.png") in msg
    # a spec given as a dict (no file) keeps resolving against the current folder
    monkeypatch.chdir(proj)
    d = parse_spec({**_dict_spec(), "target": {"textures": ["img/tex.png"]}}).check_textures()
    assert d.textures == ["img/tex.png"]
    monkeypatch.chdir(other)
    with pytest.raises(SpecError, match="looked in"):
        parse_spec({**_dict_spec(), "target": {"textures": ["img/tex.png"]}}).check_textures()


def test_decoded_files_are_cached_by_content_not_path(tmp_path):
    a = _png(tmp_path / "a" / "x.png", seed=5)
    b = tmp_path / "b" / "y.png"
    b.parent.mkdir()
    shutil.copyfile(a, b)
    assert T.load_texture_image(str(a)) is T.load_texture_image(str(b))  # one decode
    _png(b, seed=6)  # rewritten: a new digest, a new decode
    assert not np.array_equal(T.load_texture_image(str(a)), T.load_texture_image(str(b)))


def test_library_texture_cache_is_bit_identical_and_a_corrupt_entry_is_not_used(tmp_path):
    name = "checker"  # procedural and quick to generate
    path = T.cached_tile_path(name)
    assert str(path).startswith(str(tmp_path / "cache"))
    generated = T.TEXTURES[name].make()
    first = T._cached_procedural(name)  # generated, written
    assert path.is_file() and path.with_suffix(".sha256").is_file()
    cached = T._cached_procedural(name)  # read back
    assert cached.dtype == generated.dtype and np.array_equal(cached, generated) and np.array_equal(first, generated)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == path.with_suffix(".sha256").read_text().strip()
    # corrupt: other values under the old digest -> ignored, regenerated
    bad = generated.copy()
    bad[0, 0] = 0.5
    import io

    buf = io.BytesIO()
    np.save(buf, bad)
    path.write_bytes(buf.getvalue())
    got = T._cached_procedural(name)
    assert np.array_equal(got, generated) and not np.array_equal(got, bad)
    # truncated file with a matching digest file (both damaged): still not trusted
    data = path.read_bytes()[:1000]
    path.write_bytes(data)
    path.with_suffix(".sha256").write_text(hashlib.sha256(data).hexdigest())
    assert np.array_equal(T._cached_procedural(name), generated)
    # a cache entry of another library version is another file
    assert T._procedural_cache_key(name) != T._procedural_cache_key("weave")


def test_file_texture_records_are_cached_per_machine_and_a_tampered_one_is_ignored(tmp_path):
    src = _png(tmp_path / "r.png", seed=9)
    sha = hashlib.sha256(src.read_bytes()).hexdigest()
    T._INFO.clear()
    computed = T._compute_file_info(str(src), str(src), sha)  # the direct route, no cache
    first = T.texture_info(str(src))  # computed, written to the cache
    path = T._record_path(sha, ".png")
    assert path.is_file() and first == computed
    T._INFO.clear()
    other = tmp_path / "other" / "name.png"
    other.parent.mkdir()
    shutil.copyfile(src, other)
    assert T.texture_info(str(other)) == {**computed, "name": str(other), "source": str(other)}  # from the cache
    doc = json.loads(path.read_text())
    doc["record"]["beta"] = computed["beta"] + 0.5  # tampered: no longer hashes to its digest
    path.write_text(json.dumps(doc))
    T._INFO.clear()
    assert T.texture_info(str(src)) == computed


def test_a_decoder_upgrade_is_another_record_key(monkeypatch):
    """A cached record is keyed by the decoders' and numerics' versions: after an upgrade of Pillow (say) the
    old record is not served (the decode may differ), and nothing else changes the key."""
    sha = "ab" * 32
    before = T._record_path(sha, ".png")
    assert before is not None and T._record_path(sha, ".png") == before
    versions = dict(T._record_dependency_versions())
    assert set(versions) == {*T.RECORD_DEPENDENCIES, "cv2"} and versions["numpy"] == np.__version__
    for dist in ("pillow", "opencv-python-headless", "cv2", "OpenEXR", "scipy", "numba"):
        upgraded = tuple((d, "99.0" if d == dist else v) for d, v in T._record_dependency_versions())
        with monkeypatch.context() as m:
            m.setattr(T, "_record_dependency_versions", lambda up=upgraded: up)
            assert T._record_path(sha, ".png") != before, dist
    assert T._record_path(sha, ".png") == before


def test_a_source_edited_while_the_job_runs_does_not_reach_later_frames(tmp_path, monkeypatch):
    """The frames read the dataset's stored copy, not the source path: an image replaced after the first
    committed frame changes nothing (the dataset equals, byte for byte, one rendered with the image left
    alone) and it verifies."""
    proj = _project(tmp_path)
    monkeypatch.chdir(tmp_path)
    src = proj / "img" / "tex.png"
    original = src.read_bytes()
    spec = load_spec(proj / "spec.toml")

    def edit(task, entry):
        _png(src, seed=99)  # the user overwrites the image mid-run

    render_dataset(spec, tmp_path / "edited", progress=False, on_frame_committed=edit)
    assert src.read_bytes() != original
    src.write_bytes(original)
    render_dataset(load_spec(proj / "spec.toml"), tmp_path / "clean", progress=False)
    for a in sorted((tmp_path / "clean" / "frames").rglob("*.exr")):
        b = tmp_path / "edited" / a.relative_to(tmp_path / "clean")
        assert a.read_bytes() == b.read_bytes(), a.name
    assert verify_dataset(tmp_path / "edited").ok


# -- a project moved or copied with its dataset -----------------------------------------------------------
SCENE_SPEC = """name = "portable_scene"
kind = "scene"
[camera]
resolution_px = [32, 24]
fov_x_deg = 30.0
aperture_radius_mm = 8.0
focus_distances_mm = [250.0, 400.0, 700.0]
[background]
texture = "img/tex.png"
distance_mm = 600.0
[render]
renderer = "reference"
[iqm]
Lc = 1
Lr = 1
grid = [1, 1]
"""


def _render_part(spec_file, out, kind):
    """The first frame only, as a killed run leaves it."""
    if kind == "scene":
        from vtcsuite.render.scene import render_scene_dataset
        from vtcsuite.scenes.scene import load_scene_spec

        r = render_scene_dataset(load_scene_spec(spec_file), out, progress=False, max_frames=1)
    else:
        r = render_dataset(load_spec(spec_file), out, progress=False, max_frames=1)
    assert r["rendered"] == 1 and r["total"] > 1


def _frame_bytes(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((root / "frames").rglob("*.exr"))}


@pytest.mark.parametrize("kind", ["defocus", "scene"])
def test_a_project_moved_with_its_dataset_resumes_it(tmp_path, kind, capsys):
    """The user renders part of a dataset inside the project, moves the project folder, and runs the same
    command there: the spec now resolves its image to the new place (another path: another spec digest and
    frame folder by the names alone), yet it is the same spec. The job says so in one note, continues the
    dataset under its recorded texture paths, and the result equals, byte for byte, one rendered whole
    without the move; it verifies, and no second frame folder appears."""
    from vtcsuite.cli import main

    proj = _project(tmp_path)
    spec_file = proj / "spec.toml"
    if kind == "scene":
        spec_file.write_text(SCENE_SPEC)
    whole = tmp_path / "whole"
    assert main(["render", str(spec_file), "--out", str(whole), "--quiet"]) == 0
    _render_part(spec_file, proj / "ds", kind)
    moved = tmp_path / "elsewhere" / "proj"
    moved.parent.mkdir()
    shutil.move(str(proj), str(moved))
    capsys.readouterr()
    assert main(["render", str(moved / "spec.toml"), "--out", str(moved / "ds"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "holds the dataset of this spec made at another place" in err
    assert _frame_bytes(moved / "ds") == _frame_bytes(whole)
    assert verify_dataset(moved / "ds").clean
    # run again: complete, nothing rendered, the same note
    assert main(["render", str(moved / "spec.toml"), "--out", str(moved / "ds"), "--quiet"]) == 0
    assert "0 frames rendered" in capsys.readouterr().out


def test_a_moved_project_refused_for_its_lock_prints_no_continuing_note(tmp_path, capsys):
    """The moved project's dataset is being written by another job (its lock held): the render is refused,
    naming the holder, and says nothing about continuing it (the note comes once the job holds the folder)."""
    from vtcsuite.cli import main
    from vtcsuite.datasets import dataset_lock

    proj = _project(tmp_path)
    _render_part(proj / "spec.toml", proj / "ds", "defocus")
    moved = tmp_path / "elsewhere" / "proj"
    moved.parent.mkdir()
    shutil.move(str(proj), str(moved))
    capsys.readouterr()
    with dataset_lock(moved / "ds"):
        assert main(["render", str(moved / "spec.toml"), "--out", str(moved / "ds"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is being written by pid" in err
    assert "made at another place" not in err
    # the lock released: the same command continues it, and now says so
    assert main(["render", str(moved / "spec.toml"), "--out", str(moved / "ds"), "--quiet"]) == 0
    assert "holds the dataset of this spec made at another place" in capsys.readouterr().err


def test_a_moved_project_whose_image_changed_is_another_spec(tmp_path, capsys):
    """The same move, but the image was edited too: not the dataset's spec, refused as before (no note)."""
    from vtcsuite.cli import main

    proj = _project(tmp_path)
    _render_part(proj / "spec.toml", proj / "ds", "defocus")
    moved = tmp_path / "moved"
    shutil.move(str(proj), str(moved))
    _png(moved / "img" / "tex.png", seed=5)
    before = _frame_bytes(moved / "ds")
    capsys.readouterr()
    assert main(["render", str(moved / "spec.toml"), "--out", str(moved / "ds"), "--quiet"]) != 0
    err = capsys.readouterr().err
    assert "made from a different spec" in err and "another place" not in err
    assert _frame_bytes(moved / "ds") == before


def test_a_study_moved_with_its_project_continues_its_points(tmp_path, capsys):
    """A study of the user's spec (an image beside it) is rendered, then the project folder, study output
    inside, is moved: the rerun there names the moved points in one note, finds every frame kept (no cluster
    started), and study.json lists the point datasets' own spec digests."""
    from vtcsuite.experiments.study import run_study
    from vtcsuite.scenes.study import load_study

    proj = _project(tmp_path)
    (proj / "study.toml").write_text('name = "moved"\nbase = "spec.toml"\n[grid]\naperture_radius_mm = [8.0, 10.0]\n')
    plan = load_study(proj / "study.toml")
    for p in plan.points:  # the points rendered serially (as a finished study leaves them)
        render_dataset(p.spec, proj / "out" / "datasets" / p.slug, progress=False)
    moved = tmp_path / "moved"
    shutil.move(str(proj), str(moved))
    plan2 = load_study(moved / "study.toml")
    assert all(a.spec.digest != b.spec.digest for a, b in zip(plan.points, plan2.points))  # the paths moved
    capsys.readouterr()
    doc = run_study(plan2, moved / "out", progress=False, analysis=False)
    assert "2 of the 2 point datasets" in capsys.readouterr().err
    assert doc["timing"]["frames_rendered"] == 0 and doc["timing"]["frames_kept"] == doc["timing"]["total_frames"]
    for p in doc["points"]:
        assert p["spec_digest"] == json.loads((moved / "out" / p["dataset"] / "manifest.json").read_text())["spec_digest"]


def test_overwrite_of_a_moved_dataset_renders_the_spec_as_given(tmp_path, capsys):
    """--overwrite asks for the given spec's dataset in place of what is there: no continuation (whose stored
    copies the overwrite's clean-up would remove under it), the dataset re-rendered under the new paths, and it
    verifies with its own stored copies."""
    from vtcsuite.cli import main

    proj = _project(tmp_path)
    _render_part(proj / "spec.toml", proj / "ds", "defocus")
    moved = tmp_path / "moved"
    shutil.move(str(proj), str(moved))
    capsys.readouterr()
    assert main(["render", str(moved / "spec.toml"), "--out", str(moved / "ds"), "--quiet", "--overwrite"]) == 0
    out, err = capsys.readouterr()
    assert "another place" not in err and "3 frames rendered, 0 kept" in out
    m = json.loads((moved / "ds" / "manifest.json").read_text())
    assert m["spec"]["target"]["textures"] == [str((moved / "img" / "tex.png").resolve())]
    assert verify_dataset(moved / "ds").clean


def test_shards_name_a_file_texture_by_its_content_not_its_path(tmp_path):
    """The shards promise no absolute path (a moved copy gives the same bytes): a scene of the user's image
    recorded the image's absolute path in every frame's attributes; in the shards' sample JSON it is the
    image's content digest (a new-user trial found the path 110 times in one tar)."""
    import tarfile

    from vtcsuite.cli import main

    proj = _project(tmp_path)
    (proj / "spec.toml").write_text(SCENE_SPEC)
    assert main(["render", str(proj / "spec.toml"), "--out", str(proj / "ds"), "--quiet"]) == 0
    assert main(["export", str(proj / "ds"), "--out", str(tmp_path / "shards"), "--format", "shards"]) == 0
    (tar,) = sorted((tmp_path / "shards").glob("shard-*.tar"))
    assert str(tmp_path).encode() not in tar.read_bytes()
    sha = hashlib.sha256((proj / "img" / "tex.png").read_bytes()).hexdigest()
    with tarfile.open(tar) as t:
        doc = json.loads(t.extractfile(next(m for m in t.getmembers() if m.name.endswith(".json"))).read())
    assert {s["texture"] for s in doc["slices"]} == {f"sha256:{sha}"}


def test_an_output_inside_a_dataset_is_refused(tmp_path, capsys):
    """A dataset (or a generated set) written inside another dataset's folder would sit among its files, unseen
    by its verify (a new user's trial wrote a set into a scene's folder, rc 0): refused, naming both, nothing
    written."""
    from vtcsuite.cli import main

    proj = _project(tmp_path)
    assert main(["render", str(proj / "spec.toml"), "--out", str(proj / "ds"), "--quiet"]) == 0
    before = sorted(p.relative_to(proj / "ds") for p in (proj / "ds").rglob("*"))
    capsys.readouterr()
    (tmp_path / "link").symlink_to(proj / "ds", target_is_directory=True)  # a link into it is inside it too
    for args in (["render", str(proj / "spec.toml"), "--out", str(proj / "ds" / "sub")],
                 ["render", str(proj / "spec.toml"), "--out", str(tmp_path / "link" / "sub")],
                 ["generate", "dfd_random", "--n", "1", "--seed", "1", "--out", str(proj / "ds" / "frames" / "set")]):
        assert main([*args, "--quiet"]) != 0
        assert "lies inside the dataset" in capsys.readouterr().err
    # a set is not written into a dataset's own folder either
    assert main(["generate", "dfd_random", "--n", "1", "--seed", "1", "--out", str(proj / "ds"), "--quiet"]) != 0
    assert "holds a dataset" in capsys.readouterr().err
    assert sorted(p.relative_to(proj / "ds") for p in (proj / "ds").rglob("*")) == before
    assert verify_dataset(proj / "ds").clean

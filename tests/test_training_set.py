"""The training-set loader (:class:`vtcsuite.training.TrainingSet`) and ``vtcsuite export --format shards``.

References are independent of the code under test: the frames are read with the OpenEXR module
directly and the manifests with ``json``; the shards with the standard library's ``tarfile``, numpy's
``.npy`` reader and ``hashlib`` (not webdataset, which wrote them). Arrays are compared bit for bit.
The scene datasets are tiny (40 x 32 px, a 3-slice focal stack, the reference renderer in-process).
"""

import gc
import hashlib
import io
import json
import os
import pickle
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from vtcsuite.cli import main
from vtcsuite.errors import DatasetError, UsageError
from vtcsuite.render.job import render_dataset
from vtcsuite.render.scene import render_scene_dataset
from vtcsuite.scenes.scene import parse_scene_spec
from vtcsuite.scenes.spec import parse_spec
from vtcsuite.scenes.textures import TEXTURES
from vtcsuite.training import (SAMPLE_ARRAYS, SHARD_INDEX, TrainingSet, export_shards, find_scene_datasets,
                               parse_shard_size, shard_tar_size)

FOCUS_MM = [200.0, 300.0, 450.0]


def _texture(path, seed, colour=False):
    rng = np.random.default_rng(seed)
    shape = (64, 64, 3) if colour else (64, 64)
    Image.fromarray((rng.random(shape) * 255).astype(np.uint8)).save(path)
    return str(path)


def _scene(texture, out, *, frames, distance_mm, aperture_mm=8.0, channels=None, max_frames=None):
    spec = parse_scene_spec({**({"output": {"channels": channels}} if channels else {}),
        "name": out.name, "kind": "scene",
        "camera": {"resolution_px": [40, 32], "fov_x_deg": 30.0, "aperture_radius_mm": aperture_mm,
                   "focus_distances_mm": FOCUS_MM},
        "background": {"texture": texture, "distance_mm": distance_mm},
        "motion": {"frames": frames, "step_mm": 40.0, "speed_mm_s": 40.0},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 2, "grid": [2, 2]}}, source=out.name)
    render_scene_dataset(spec.check_textures(), out, progress=False, max_frames=max_frames)
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    base = tmp_path_factory.mktemp("training")
    grey = [_texture(base / "a.png", 1), _texture(base / "b.png", 2)]
    rgb = _texture(base / "c.png", 3, colour=True)
    tset = base / "set"
    scenes = [_scene(grey[0], tset / "scene-00000", frames=2, distance_mm=600.0),
              _scene(grey[1], tset / "scene-00001", frames=1, distance_mm=500.0, aperture_mm=5.0),
              _scene(grey[0], tset / "nested" / "scene-00002", frames=2, distance_mm=700.0)]
    defocus = base / "defocus"
    render_dataset(parse_spec({
        "name": "defocus", "camera": {"resolution_px": [40, 32], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                                      "focus_distance_mm": 200.0},
        "target": {"textures": [grey[0]]},
        "trajectory": {"start_mm": 600.0, "stop_mm": 400.0, "step_mm": 200.0, "speed_mm_s": 100.0},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 2, "window_fraction": 0.8}},
        source="defocus").check_textures(), defocus, progress=False)
    colour = _scene(rgb, base / "colour", frames=1, distance_mm=600.0)
    return {"base": base, "set": tset, "scenes": scenes, "defocus": defocus, "colour": colour}


# -- independent reads -------------------------------------------------------------------------------
def _exr(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {n: np.array(c.pixels) for n, c in f.channels().items()}


def _samples_of(root):
    """Per motion frame of the dataset (manifest read with json), the slices' (attributes, EXR channels)."""
    m = json.loads((Path(root) / "manifest.json").read_text())
    frames = {}
    for e in m["frames"]:
        a = e["attributes"]
        frames.setdefault(a["frame_index"], {})[a["slice_index"]] = (a, _exr(Path(root) / e["path"]))
    return {fi: [s[j] for j in sorted(s)] for fi, s in sorted(frames.items())}


def _bits_equal(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _expected(root, frame_index, colour=False):
    slices = _samples_of(root)[frame_index]
    img = (lambda ch: np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)) if colour else (lambda ch: ch["Y"])
    a0, c0 = slices[0]
    return {
        "stack": np.stack([img(ch) for _, ch in slices]).astype(np.float32),
        "focus_distances_mm": np.array([a["focus_distance_mm"] for a, _ in slices], dtype=np.float64),
        "depth_mm": c0["depth.Z"].astype(np.float32),
        "coc_px": np.stack([ch["coc_px"] for _, ch in slices]).astype(np.float32),
        "aif": (np.stack([c0["aif.R"], c0["aif.G"], c0["aif.B"]], axis=-1) if colour else c0["aif.Y"]).astype(np.float32),
        "resolution_px": np.array([a0["width_px"], a0["height_px"]], dtype=np.int64),
        "f_px": a0["focal_length_px"], "aperture_radius_mm": a0["aperture_radius_mm"],
        "camera_z_mm": a0["camera_z_mm"], "time_s": a0["time_s"], "frame_index": frame_index,
    }


def _check_sample(got, root, frame_index, colour=False):
    want = _expected(root, frame_index, colour)
    for k in SAMPLE_ARRAYS:
        assert _bits_equal(got[k], want[k]), (root, frame_index, k)
    for k in ("f_px", "aperture_radius_mm", "camera_z_mm", "time_s", "frame_index"):
        assert got[k] == want[k], (root, frame_index, k)


# -- discovery -----------------------------------------------------------------------------------------
def test_a_folder_is_searched_to_depth_two_sorted_and_other_kinds_are_skipped(data, tmp_path):
    assert find_scene_datasets(data["set"]) == sorted(data["scenes"])  # nested/scene-00002 sorts first
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "a").symlink_to(data["scenes"][1], target_is_directory=True)
    (mixed / "b").symlink_to(data["defocus"], target_is_directory=True)
    deep = mixed / "x" / "y"
    deep.mkdir(parents=True)
    (deep / "z").symlink_to(data["scenes"][0], target_is_directory=True)  # depth 3: not searched
    assert find_scene_datasets(mixed) == [mixed / "a"]
    assert TrainingSet(mixed).scene_ids == ("a",)


def test_generate_json_gives_the_order_and_a_missing_scene_is_named(data, tmp_path):
    gen = tmp_path / "gen"
    gen.mkdir()
    for s in data["scenes"][:2]:
        (gen / s.name).symlink_to(s, target_is_directory=True)
    doc = {"format": "vtcsuite-generate/1", "scenes": [{"index": 1, "folder": "scene-00001"},
                                                       {"index": 0, "folder": "scene-00000"}]}
    (gen / "generate.json").write_text(json.dumps(doc))
    ts = TrainingSet(gen)
    assert ts.scene_ids == ("scene-00001", "scene-00000")
    assert [k for k in ts.keys] == [("scene-00001", 0), ("scene-00000", 0), ("scene-00000", 1)]
    doc["scenes"].append({"index": 2, "folder": "scene-00002"})
    (gen / "generate.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"generate\.json: lists 1 scene\(s\) without a dataset, e\.g\. 'scene-00002'"):
        TrainingSet(gen)


# -- the loader against independent reads ------------------------------------------------------------------
def test_length_shapes_and_every_value_equal_the_exr_files(data):
    ts = TrainingSet(data["set"])
    assert len(ts) == 2 + 1 + 2
    order = sorted(data["scenes"])
    assert [ts.datasets[k] for k in range(3)] == order
    assert ts.keys == [("nested/scene-00002", 0), ("nested/scene-00002", 1), ("scene-00000", 0),
                       ("scene-00000", 1), ("scene-00001", 0)]
    for i, (sid, fi) in enumerate(ts.keys):
        s = ts[i]
        assert s["stack"].shape == (3, 32, 40) and s["coc_px"].shape == (3, 32, 40)
        assert s["depth_mm"].shape == s["aif"].shape == (32, 40)
        assert s["scene_id"] == sid and s["frame_index"] == fi and s["scene_index"] == ts.scene_ids.index(sid)
        _check_sample(s, data["set"] / sid, fi)
        assert list(s["focus_distances_mm"]) == FOCUS_MM
    assert ts[-1]["scene_id"] == "scene-00001" and ts[-1]["aperture_radius_mm"] == 5.0
    with pytest.raises(IndexError, match="sample 5 out of range"):
        ts[5]
    # the truths: every slice's manifest attributes, in slice order
    m = json.loads((data["set"] / "scene-00001" / "manifest.json").read_text())
    assert ts.truths(4) == [e["attributes"] for e in m["frames"]]


def test_depth_and_aif_are_the_same_in_every_slice_so_one_is_kept(data):
    for fi, slices in _samples_of(data["scenes"][0]).items():
        for _, ch in slices[1:]:
            assert _bits_equal(ch["depth.Z"], slices[0][1]["depth.Z"])
            assert _bits_equal(ch["aif.Y"], slices[0][1]["aif.Y"])  # exact pinhole reference: no noise


def test_colour_stacks_and_a_grey_scene_refused_in_colour(data):
    ts = TrainingSet(data["colour"], colour=True)
    s = ts[0]
    assert s["stack"].shape == (3, 32, 40, 3) and s["aif"].shape == (32, 40, 3)
    _check_sample(s, data["colour"], 0, colour=True)
    assert ts.scene_ids == ("colour",)
    # a grey scene among colour ones: refused when the set is made (not at its first sample, mid-epoch), counted
    with pytest.raises(DatasetError, match=r"colour=True needs every scene colour .*1 of the 2 scenes are grey or "
                                           r"hold no aif\.R, aif\.G, aif\.B \(scene-00000\)"):
        TrainingSet([data["colour"], data["scenes"][0]], colour=True)
    TrainingSet([data["colour"], data["scenes"][0]])  # grey samples of both: fine


def test_a_list_of_sources_and_a_transform(data):
    ts = TrainingSet([data["scenes"][1], data["set"] / "nested"], transform=lambda s: s["depth_mm"].mean())
    assert ts.scene_ids == ("scene-00001", "scene-00002")
    assert len(ts) == 3
    assert ts[0] == _exr(data["scenes"][1] / "frames" / "000_s00_F00200.00mm.exr")["depth.Z"].mean()
    with pytest.raises(DatasetError, match="given twice"):
        TrainingSet([data["scenes"][1], data["scenes"][1]])


def _worker_items(blob, indexes):
    ts = pickle.loads(blob)
    return [ts[i] for i in indexes]


def test_pickled_for_dataloader_workers_without_torch(data):
    """What a DataLoader does with a map-style Dataset: pickle it into worker processes, each calling
    ``ds[i]``, then collate the samples (here: stacking each array along a new batch axis)."""
    ts = TrainingSet(data["set"])
    first = ts[2]
    blob = pickle.dumps(ts)
    assert len(blob) < 4096  # the dataset list and the index, no readers and no pixels
    ts2 = pickle.loads(blob)
    assert ts2._scenes == {} and len(ts2) == len(ts)
    for k in SAMPLE_ARRAYS:
        assert _bits_equal(ts2[2][k], first[k])
    # a spawned process (DataLoader's multiprocessing context on macOS and Windows) re-opens what it reads
    code = ("import pickle, sys\n"
            "ts = pickle.loads(sys.stdin.buffer.read())\n"
            "out = [ts[i] for i in (0, 3)]\n"
            "assert 'torch' not in sys.modules\n"
            "sys.stdout.buffer.write(pickle.dumps(out))\n")
    r = subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr.decode()
    items = pickle.loads(r.stdout)
    for i, got in zip((0, 3), items):
        _check_sample(got, data["set"] / ts.keys[i][0], ts.keys[i][1])
    batch = {k: np.stack([s[k] for s in items]) for k in SAMPLE_ARRAYS}
    assert batch["stack"].shape == (2, 3, 32, 40) and batch["resolution_px"].tolist() == [[40, 32], [40, 32]]


def test_a_torch_dataloader_batches_it_where_torch_is_installed(data):
    torch = pytest.importorskip("torch")
    from torch.utils.data import DataLoader

    ts = TrainingSet(data["scenes"][0])
    (batch,) = list(DataLoader(ts, batch_size=2, num_workers=0))
    assert tuple(batch["stack"].shape) == (2, 3, 32, 40) and batch["stack"].dtype == torch.float32
    assert batch["scene_id"] == ["scene-00000", "scene-00000"]


# -- shards ------------------------------------------------------------------------------------------------
def _read_shard(path):
    """{key: {member suffix: bytes}} of a tar shard, read with the standard library only."""
    out = {}
    with tarfile.open(path, "r") as tar:
        for m in tar.getmembers():
            assert m.isfile()
            key, _, ext = m.name.partition(".")
            out.setdefault(key, {})[ext] = tar.extractfile(m).read()
    return out


def _npy(b):
    return np.load(io.BytesIO(b), allow_pickle=False)


def test_shards_hold_every_sample_bit_for_bit_with_their_index(data, tmp_path):
    out = tmp_path / "shards"
    r = export_shards(data["set"], out, shard_size=2)
    index = json.loads((out / SHARD_INDEX).read_text())
    assert index["format"] == "vtcsuite-shards/1" and index["n_samples"] == 5
    assert [s["n_samples"] for s in index["shards"]] == [2, 2, 1]
    assert r["n_shards"] == 3 and index["shard_size"] == {"samples": 2}
    assert set(index["arrays"]) == set(SAMPLE_ARRAYS)
    assert index["arrays"]["depth_mm"]["unit"] == "mm" and index["arrays"]["coc_px"]["unit"] == "px"
    assert "raw float32" in index["arrays"]["stack"]["unit"]
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "shard-000000.tar", "shard-000001.tar", "shard-000002.tar", SHARD_INDEX]
    ts = TrainingSet(data["set"])
    i = 0
    for shard in index["shards"]:
        p = out / shard["path"]
        assert hashlib.sha256(p.read_bytes()).hexdigest() == shard["sha256"]
        assert p.stat().st_size == shard["size_bytes"]
        members = _read_shard(p)
        assert list(members) == shard["keys"]
        for key, m in members.items():
            sid, fi = ts.keys[i]
            meta = json.loads(m["json"])
            assert (meta["scene_id"], meta["frame_index"]) == (sid, fi)
            assert set(m) == {f"{k}.npy" for k in SAMPLE_ARRAYS} | {"json"}
            arrays = {k: _npy(m[f"{k}.npy"]) for k in SAMPLE_ARRAYS}
            _check_sample({**arrays, **{k: meta[k] for k in ("f_px", "aperture_radius_mm", "camera_z_mm",
                                                             "time_s", "frame_index")}}, data["set"] / sid, fi)
            loader = ts[i]
            for k in SAMPLE_ARRAYS:
                assert _bits_equal(arrays[k], loader[k])
            man = json.loads((data["set"] / sid / "manifest.json").read_text())
            # every slice's attributes, a file texture named by its content digest instead of its absolute path
            files = {n: f"sha256:{r['sha256']}" for n, r in man["textures"].items() if n not in TEXTURES}
            want = [{k: files.get(v, v) if isinstance(v, str) else v for k, v in e["attributes"].items()}
                    for e in man["frames"] if e["attributes"]["frame_index"] == fi]
            assert meta["slices"] == want
            assert not any(isinstance(v, str) and v.startswith("/") for sl in meta["slices"] for v in sl.values())
            assert meta["source"]["content_digest"] == man["content_digest"]
            i += 1
    assert i == len(ts)
    assert [s["n_samples"] for s in index["sources"]] == [2, 2, 1]


def test_shards_are_reproducible_byte_for_byte(data, tmp_path):
    a = export_shards(data["scenes"][0], tmp_path / "a", shard_size="1")
    b = export_shards(data["scenes"][0], tmp_path / "b", shard_size="1")
    assert [s["sha256"] for s in a["shards"]] == [s["sha256"] for s in b["shards"]]


def test_shard_size_in_bytes_packs_greedily_under_the_limit(data, tmp_path):
    one = export_shards(data["set"], tmp_path / "one", shard_size=1)
    member_sizes = []
    for s in one["shards"]:
        with tarfile.open(tmp_path / "one" / s["path"]) as tar:
            member_sizes.append([m.size for m in tar.getmembers()])
            assert s["size_bytes"] == shard_tar_size(member_sizes[-1])  # the size formula, against real tars
    limit = shard_tar_size(member_sizes[0] + member_sizes[1])  # exactly two samples fit in the first shard
    r = export_shards(data["set"], tmp_path / "bytes", shard_size=f"{limit}B")
    counts = [s["n_samples"] for s in r["shards"]]
    assert sum(counts) == 5 and counts[0] == 2
    start = 0
    for s in r["shards"]:
        assert s["size_bytes"] <= limit
        n = s["n_samples"]
        if start + n < 5:  # greedy: the next sample would not have fitted
            assert shard_tar_size(sum(member_sizes[start:start + n + 1], [])) > limit
        start += n
    small = export_shards(data["set"], tmp_path / "small", shard_size="1KB")  # smaller than one sample
    assert [s["n_samples"] for s in small["shards"]] == [1] * 5


@pytest.mark.parametrize("text, want", [("7", {"samples": 7}), (3, {"samples": 3}), ("64KB", {"bytes": 64000}),
                                        ("1GiB", {"bytes": 2**30}), ("1.5MB", {"bytes": 1500000})])
def test_shard_size_parses_samples_or_bytes(text, want):
    assert parse_shard_size(text) == want


@pytest.mark.parametrize("text", ["0", "-3", "2.5", "ten", "0MB", ""])
def test_a_bad_shard_size_is_named(text):
    with pytest.raises(UsageError, match=r"--shard-size"):
        parse_shard_size(text)


def test_webdataset_reads_the_shards_where_installed(data, tmp_path):
    wds = pytest.importorskip("webdataset")
    export_shards(data["scenes"][0], tmp_path / "w", shard_size=1)
    urls = sorted(str(p) for p in (tmp_path / "w").glob("shard-*.tar"))
    got = list(wds.WebDataset(urls, shardshuffle=False).decode())
    assert [g["__key__"] for g in got] == ["s000000_f0000", "s000000_f0001"]
    for fi, g in enumerate(got):
        _check_sample({**{k: g[f"{k}.npy"] for k in SAMPLE_ARRAYS},
                       **{k: g["json"][k] for k in ("f_px", "aperture_radius_mm", "camera_z_mm", "time_s",
                                                    "frame_index")}}, data["scenes"][0], fi)


# -- the command line and bad input ----------------------------------------------------------------------
def test_the_export_command_writes_shards_of_a_folder(data, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["export", str(data["set"]), "--out", str(out), "--format", "shards", "--shard-size", "4"]) == 0
    text = capsys.readouterr().out
    assert "5 samples of 3 scene dataset(s) in 2 shard(s)" in text
    assert [s["n_samples"] for s in json.loads((out / SHARD_INDEX).read_text())["shards"]] == [4, 1]


def _fails(args, capsys, *needles):
    assert main(args) == 2
    err = capsys.readouterr().err
    for n in needles:
        assert n in err, (n, err)
    return err


def test_bad_input_is_named_and_writes_nothing(data, tmp_path, capsys):
    out = tmp_path / "never"
    empty = tmp_path / "empty"
    empty.mkdir()
    _fails(["export", str(empty), "--out", str(out), "--format", "shards"], capsys, str(empty), "no scene dataset")
    _fails(["export", str(data["defocus"]), "--out", str(out), "--format", "shards"], capsys,
           str(data["defocus"]), "a defocus dataset")
    _fails(["export", str(data["set"]), "--out", str(out), "--format", "shards", "--shard-size", "0"], capsys,
           "--shard-size '0'")
    _fails(["export", str(data["set"]), "--out", str(out), "--format", "shards", "--channels", "Y"], capsys,
           "--channels 'Y'")
    _fails(["export", str(data["scenes"][0]), "--out", str(out), "--shard-size", "4"], capsys,
           "--shard-size applies to --format shards only")
    _fails(["export", str(data["scenes"][0]), "--out", str(data["scenes"][0] / "sh"), "--format", "shards"], capsys,
           "lies inside the input dataset")
    assert not out.exists() and not (data["scenes"][0] / "sh").exists()


def test_a_folder_holding_a_users_file_is_refused_and_kept_with_overwrite(data, tmp_path, capsys):
    out = tmp_path / "user"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _fails(["export", str(data["scenes"][1]), "--out", str(out), "--format", "shards"], capsys, "notes.txt")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert main(["export", str(data["scenes"][1]), "--out", str(out), "--format", "shards", "--overwrite"]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "shard-000000.tar").is_file()
    # a second export with fewer shards removes the first one's extra shards, never the user's file
    assert main(["export", str(data["scenes"][0]), "--out", str(out), "--format", "shards", "--overwrite",
                 "--shard-size", "1"]) == 0
    assert main(["export", str(data["scenes"][1]), "--out", str(out), "--format", "shards", "--overwrite"]) == 0
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert names == ["notes.txt", "shard-000000.tar", SHARD_INDEX]


def test_the_documented_example_runs(data, tmp_path, monkeypatch):
    """docs/datasets.md's training-set example, run as written in a folder where out/set is this test's set."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "datasets.md").read_text()
    section = page.split("## Training sets", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "set").symlink_to(data["set"], target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/datasets.md", "exec"), {})
    assert (tmp_path / "out" / "shards" / SHARD_INDEX).is_file()


def test_an_earlier_shard_export_in_the_folder_leaves_no_stale_shard(data, tmp_path):
    out = tmp_path / "again"
    assert export_shards(data["set"], out, shard_size=1)["n_shards"] == 5
    assert export_shards(data["scenes"][1], out)["n_shards"] == 1  # no --overwrite: the folder is the suite's
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["shard-000000.tar", SHARD_INDEX]
    with tarfile.open(out / "shard-000000.tar") as tar:
        assert json.loads(tar.extractfile("s000000_f0000.json").read())["scene_id"] == "scene-00001"


def test_a_missing_channel_or_slice_is_named(data, tmp_path):
    tex = str(data["base"] / "a.png")
    no_depth = _scene(tex, tmp_path / "no_depth", frames=1, distance_mm=600.0, channels=["Y", "coc_px", "aif.Y"])
    with pytest.raises(DatasetError, match=r"no_depth'?: the frames hold no 'depth\.Z' channel .*output\.channels"):
        TrainingSet(no_depth)[0]
    part = _scene(tex, tmp_path / "part", frames=2, distance_mm=600.0, max_frames=4)  # frame 1: slice 0 only
    with pytest.raises(DatasetError, match=r"part does not verify, dataset incomplete"):  # open_frames' refusal
        TrainingSet(part).open()
    with pytest.raises(DatasetError, match=r"part'?: frame 1 has slices 0 of 3: the dataset is incomplete"):
        TrainingSet(part, verify=False)[0]  # unverified: a sample still needs every slice
    short = _scene(tex, tmp_path / "short", frames=2, distance_mm=600.0, max_frames=3)  # frame 1 not begun
    with pytest.raises(DatasetError, match=r"short'?: holds frames 0 of the 2 its spec's motion\.frames names"):
        TrainingSet(short, verify=False).open()
    with pytest.raises(DatasetError, match="no such folder"):
        TrainingSet(tmp_path / "nothere")


def test_the_loader_needs_no_webdataset_and_the_export_names_it(data, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "webdataset", None)  # `import webdataset` now raises ImportError
    ts = TrainingSet(data["scenes"][1])
    _check_sample(ts[0], data["scenes"][1], 0)
    with pytest.raises(UsageError, match=r"needs the webdataset package \(pip install webdataset\)"):
        export_shards(data["scenes"][1], tmp_path / "nowds")
    assert not (tmp_path / "nowds").exists()


def test_len_opens_no_dataset_and_a_sample_opens_only_its_own(data, monkeypatch):
    import vtcsuite.training as training

    opened = []
    real = training.open_frames
    monkeypatch.setattr(training, "open_frames", lambda path, **kw: opened.append(Path(path).name) or real(path, **kw))
    ts = TrainingSet(data["set"])
    assert len(ts) == 5 and opened == []  # from each manifest's spec: motion.frames
    ts[3]
    ts[2]
    assert opened == ["scene-00000"]  # once per process
    assert len(pickle.loads(pickle.dumps(ts)).open()._scenes) == 3 and len(opened) == 4


# -- review findings: a failed re-export, in-place edits, moved sources, foreign shards, generate.json ----
def _copy_set(data, tmp_path, name="src"):
    dst = tmp_path / name
    shutil.copytree(data["set"], dst, symlinks=True)
    return dst


def _frame_path(root, i=0):
    return Path(root) / json.loads((Path(root) / "manifest.json").read_text())["frames"][i]["path"]


def _edit_in_place(path):
    """Change bytes of an EXR keeping its size and mtime (what a verified stamp cannot see) and keeping it
    readable: a header string (the renderer's name) in upper case."""
    st = path.stat()
    b = path.read_bytes()
    assert b.count(b"reference") >= 1
    path.write_bytes(b.replace(b"reference", b"REFERENCE", 1))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def _visible(folder):
    return {p.name: p.read_bytes() for p in Path(folder).iterdir() if not p.name.startswith(".")}


def test_a_failed_re_export_leaves_the_earlier_export_as_it_was(data, tmp_path, monkeypatch):
    from vtcsuite import training

    out = tmp_path / "out"
    export_shards(data["set"], out, shard_size=1)
    before = _visible(out)
    assert len(before) == 6
    real = training.TrainingSet.sample

    def failing(self, k, frame_index):
        if k == 2:  # the last scene: shards of the first two are written by then
            raise DatasetError("injected failure")
        return real(self, k, frame_index)

    monkeypatch.setattr(training.TrainingSet, "sample", failing)
    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="injected failure"):
            export_shards(data["set"], out, shard_size=2, overwrite=overwrite)
        gc.collect()
        assert _visible(out) == before  # the earlier export, its index and every shard, byte for byte
        assert [p.name for p in out.iterdir() if p.name.startswith(".shard")] == []  # no temporary left
    assert unraisable == []  # no "Exception ignored in _Stream.__del__": the tar stream was closed first
    monkeypatch.setattr(training.TrainingSet, "sample", real)
    r = export_shards(data["set"], out, shard_size=2)  # and a later export still replaces it
    assert r["n_shards"] == 3 and sorted(_visible(out)) == ["shard-000000.tar", "shard-000001.tar",
                                                             "shard-000002.tar", SHARD_INDEX]


def test_a_frame_changed_in_place_is_refused_though_its_stamp_matches(data, tmp_path):
    src = _copy_set(data, tmp_path)
    export_shards(src, tmp_path / "first")  # verifies in full and leaves the verified stamps
    frame = _frame_path(src / "scene-00001", 1)
    _edit_in_place(frame)
    with pytest.raises(DatasetError, match=rf"{frame.name}.*sha256"):
        export_shards(src, tmp_path / "second")
    assert not (tmp_path / "second" / SHARD_INDEX).exists()


def test_shards_of_a_moved_copy_are_the_same_bytes(data, tmp_path):
    a = _copy_set(data, tmp_path, "here")
    export_shards(a, tmp_path / "sa", shard_size=2)
    b = tmp_path / "elsewhere" / "moved"
    shutil.copytree(a, b, symlinks=True)
    export_shards(b, tmp_path / "sb", shard_size=2)
    sa, sb = _visible(tmp_path / "sa"), _visible(tmp_path / "sb")
    assert sorted(sa) == sorted(sb) and len(sa) == 4
    for name in sa:
        if name != SHARD_INDEX:
            assert sa[name] == sb[name], name
    for m in _read_shard(tmp_path / "sb" / "shard-000000.tar").values():
        assert str(tmp_path).encode() not in m["json"]
        meta = json.loads(m["json"])
        man = json.loads((b / meta["scene_id"] / "manifest.json").read_text())
        assert meta["source"]["content_digest"] == man["content_digest"]
        want = [e["sha256"] for e in man["frames"] if e["attributes"]["frame_index"] == meta["frame_index"]]
        assert [f["sha256"] for f in meta["source"]["frames"]] == want
    index = json.loads((tmp_path / "sb" / SHARD_INDEX).read_text())
    assert index["sources"][0]["path"] == str((b / "nested" / "scene-00002").resolve())  # the index keeps paths


def test_a_file_named_like_a_shard_the_suite_did_not_write_is_refused(data, tmp_path, capsys):
    out = tmp_path / "out"
    export_shards(data["scenes"][1], out)
    (out / "shard-000007.tar").write_bytes(b"a user's file")
    before = _visible(out)
    for extra in ([], ["--overwrite"]):
        _fails(["export", str(data["scenes"][1]), "--out", str(out), "--format", "shards", *extra], capsys,
               "shard-000007.tar", "shard-*.tar", "move it")
        assert _visible(out) == before
    (out / "shard-000007.tar").unlink()
    with open(out / "shard-000000.tar", "ab") as f:  # the suite's shard, changed by the user
        f.write(b"\0" * 512)
    before = _visible(out)
    with pytest.raises(UsageError, match="shard-000000.tar"):
        export_shards(data["scenes"][1], out, overwrite=True)
    assert _visible(out) == before


def test_generate_json_gives_exactly_its_scenes_and_a_listed_scene_not_complete_is_named(data, tmp_path):
    gen = tmp_path / "gen"
    gen.mkdir()
    for s in data["scenes"]:
        (gen / s.name).symlink_to(s, target_is_directory=True)  # scene-00000, -00001, -00002
    doc = {"format": "vtcsuite-generate/1", "scenes": [{"index": 1, "folder": "scene-00001", "status": "complete"}]}
    (gen / "generate.json").write_text(json.dumps(doc))
    with pytest.warns(UserWarning, match=r"2 scene dataset\(s\) .*not list.*'scene-00000', 'scene-00002'"):
        ts = TrainingSet(gen)
    assert ts.scene_ids == ("scene-00001",) and len(ts) == 1
    with pytest.warns(UserWarning, match="not list"):
        r = export_shards(gen, tmp_path / "sh")
    assert [s["scene_id"] for s in r["sources"]] == ["scene-00001"]
    doc["scenes"].append({"index": 0, "folder": "scene-00000", "status": "partial"})
    (gen / "generate.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"generate\.json: lists 'scene-00000' with status 'partial'"):
        TrainingSet(gen)

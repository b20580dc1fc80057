"""The user-facing reader (vtcsuite.reader): any dataset kind as numpy arrays with its ground truth.

Every check reads the same files through an independent route: the manifest with ``json`` and the
EXR files with the OpenEXR binding directly, and selections against a brute-force filter of the
manifest's entries. Datasets: a reference-renderer defocus dataset (48x40 px, two file textures,
four ranges), a copy whose frames carry companion channels (R, G, B, depth.Z, coc_px), a
three-frame sequence, and a scene dataset (kind = "scene": two frames x two focus slices of a
fronto-parallel background, reference renderer).
"""

import json
import math
import shutil

import numpy as np
import OpenEXR
import pytest
from PIL import Image

import vtcsuite.reader as reader_module
from vtcsuite.datasets import read_manifest, write_exr, write_manifest
from vtcsuite.errors import DatasetError
from vtcsuite.fileio import sha256_file
from vtcsuite.reader import DatasetReader, open_frames
from vtcsuite.render.job import render_dataset
from vtcsuite.render.scene import render_scene_dataset
from vtcsuite.render.sequence import render_sequence
from vtcsuite.scenes.scene import parse_scene_spec
from vtcsuite.scenes.sequence import load_sequence_spec
from vtcsuite.scenes.spec import parse_spec


def _texture(path, seed):
    rng = np.random.default_rng(seed)
    Image.fromarray((rng.random((64, 64)) * 255).astype(np.uint8)).save(path)
    return str(path)


def _spec(textures):
    return parse_spec({
        "name": "reader", "camera": {"resolution_px": [48, 40], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                                     "focus_distance_mm": 200.0},
        "target": {"textures": textures},
        "trajectory": {"start_mm": 600.0, "stop_mm": 250.0, "step_mm": 100.0, "speed_mm_s": 100.0},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 3, "window_fraction": 0.8}},
        source="reader").check_textures()


def add_companion_channels(root):
    """Rewrite every frame of the dataset ``root`` with R, G, B, depth.Z (a tilted depth ramp, mm) and
    coc_px (its signed blur radius a f (1/R0 - 1/Z), px) beside Y, same header; manifest re-stamped."""
    m = read_manifest(root)
    for e in m["frames"]:
        a = e["attributes"]
        p = root / e["path"]
        with OpenEXR.File(str(p)) as f:
            Y = np.array(f.channels()["Y"].pixels, dtype=np.float32)
        H, W = Y.shape
        cols = np.arange(W) + 0.5
        Z = (a["range_mm"] * (1.0 + 0.6 * (cols - W / 2) / W))[None, :] * np.ones((H, 1))
        coc = a["aperture_radius_mm"] * a["focal_length_px"] * (1 / a["focus_distance_mm"] - 1 / Z)
        write_exr(p, Y, a, extra_channels={"R": 1.2 * Y, "G": Y, "B": 0.7 * Y, "depth.Z": Z, "coc_px": coc})
        e["sha256"] = sha256_file(p)
    write_manifest(root, m)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    base = tmp_path_factory.mktemp("reader")
    tex = [_texture(base / "dots.png", 1), _texture(base / "grain.png", 2)]
    defocus = base / "defocus"
    render_dataset(_spec(tex), defocus, progress=False)
    multi = base / "multi"
    shutil.copytree(defocus, multi)
    add_companion_channels(multi)
    seq = base / "seq"
    s = load_sequence_spec("ttc_nasa").with_overrides({
        "camera.resolution_px": [48, 32], "camera.fx_px": 56.0, "camera.fy_px": 56.0, "motion.frames": 3,
        "render.supersample": 1, "target.texture": tex[0]})
    render_sequence(s, seq, progress=False)
    scene = base / "scene"
    render_scene_dataset(scene_spec(tex[1]), scene, progress=False)
    return {"defocus": defocus, "multi": multi, "seq": seq, "scene": scene, "textures": tex, "base": base}


def scene_spec(texture):
    return parse_scene_spec({
        "name": "reader_scene", "kind": "scene",
        "camera": {"resolution_px": [48, 40], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                   "focus_distances_mm": [200.0, 400.0]},
        "background": {"texture": texture, "distance_mm": 600.0},
        "motion": {"frames": 2, "step_mm": 50.0, "speed_mm_s": 50.0},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 2, "grid": [2, 2]}}, source="reader_scene").check_textures()


def _exr(path):
    """Channels and header of an EXR, read with the OpenEXR binding (not through vtcsuite); each
    channel by its own name (by default the binding merges R, G, B into one "RGB" array)."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return ({n: np.array(c.pixels) for n, c in f.channels().items()}, dict(f.header()))


def _entries(root):
    return json.loads((root / "manifest.json").read_text())["frames"]


@pytest.mark.parametrize("name, want", [("defocus", ("Y",)), ("multi", ("Y", "R", "G", "B", "depth.Z", "coc_px")),
                                        ("seq", ("Y", "ttc_true_s"))])
def test_channels_are_those_the_frames_hold(data, name, want):
    r = open_frames(data[name])
    assert r.channels == want
    for e in _entries(data[name]):
        assert set(_exr(data[name] / e["path"])[0]) == set(want)


def test_a_scene_dataset_reads_by_frame_and_slice(data):
    root = data["scene"]
    r = open_frames(root)
    entries = _entries(root)
    declared = entries[0]["attributes"]["channel_list"].split(",")  # the channels its spec asked for
    assert r.kind == "scene" and set(r.channels) == set(declared) and r.channels[0] == "Y"
    assert r.keys == [(e["attributes"]["frame_index"], e["attributes"]["slice_index"]) for e in entries]
    far = r.select(focus_distance_mm=400.0)
    assert far.keys == [(0, 1), (1, 1)]
    for s in far:
        pixels, _ = _exr(s.path)
        assert s.truth["focus_distance_mm"] == 400.0
        assert all(np.array_equal(s.channels[c], pixels[c]) for c in r.channels)
    with pytest.raises(ValueError, match=r"no frame matches focus_distance_mm=300.0 .*focus_distance_mm: 200, 400"):
        r.select(focus_distance_mm=300.0)


@pytest.mark.parametrize("name", ["multi", "seq"])
def test_every_sample_equals_its_file_and_manifest_entry(data, name):
    r = open_frames(data[name])
    entries = _entries(data[name])
    assert len(r) == len(entries)
    kind_key = ("texture", "frame_index") if name == "multi" else ("frame_index",)
    for s, e in zip(r, entries):
        assert s.path == data[name] / e["path"]
        assert s.key == tuple(e["attributes"][k] for k in kind_key)
        assert s.truth == e["attributes"]
        assert all(type(v) in (int, float, str) for v in s.truth.values())
        pixels, header = _exr(s.path)
        assert set(s.channels) == set(r.channels)
        for c, a in s.channels.items():
            assert a.dtype == np.float32 and a.shape == pixels[c].shape
            assert np.array_equal(a, pixels[c])
        for k, v in s.truth.items():  # the manifest's truth is the header's, to the header's float32
            hv = header[k]
            assert (float(np.float32(v)) == float(np.float32(hv))) if isinstance(v, float) else v == hv, k


def test_the_reader_reads_pixels_only_when_a_sample_is_used(data, monkeypatch):
    calls = []
    real = reader_module.read_exr_file
    monkeypatch.setattr(reader_module, "read_exr_file", lambda *a, **k: calls.append(a[0]) or real(*a, **k))
    r = open_frames(data["multi"]).select(texture=data["textures"][1], channels=["Y", "depth.Z"])
    samples = list(r)
    assert calls == [] and len(samples) == 4
    _ = samples[2].channels["depth.Z"], samples[2].channels["Y"], samples[2]["Y"]
    assert calls == [samples[2].path]  # read once, both channels, then kept


def _brute(root, pred):
    return [(e["attributes"]["texture"], e["attributes"]["frame_index"]) for e in _entries(root) if pred(e["attributes"])]


def test_select_matches_a_brute_force_filter_of_the_manifest(data):
    root = data["defocus"]
    r = open_frames(root)
    t0, t1 = data["textures"]
    cases = [
        ({"texture": t1}, lambda a: a["texture"] == t1),
        ({"range_mm": (300.0, 500.0)}, lambda a: 300.0 <= a["range_mm"] <= 500.0),
        ({"range_mm": (None, 400.0), "texture": t0}, lambda a: a["range_mm"] <= 400.0 and a["texture"] == t0),
        ({"range_mm": 500}, lambda a: a["range_mm"] == 500.0),
        ({"frame_index": [0, 3]}, lambda a: a["frame_index"] in (0, 3)),
        ({"focus_distance_mm": 200.0}, lambda a: True),
        ({"time_s": lambda t: t > 1.5}, lambda a: a["time_s"] > 1.5),
    ]
    for criteria, pred in cases:
        sel = r.select(**criteria)
        assert sel.keys == _brute(root, pred), criteria
        assert all(isinstance(s, reader_module.Sample) for s in sel)
    assert r.select(texture=t0).select(range_mm=(450, None)).keys == [(t0, 0), (t0, 1)]
    assert r.values("texture") == sorted(data["textures"])
    assert r.values("range_mm") == [300.0, 400.0, 500.0, 600.0]


def test_select_errors_name_the_attribute_channel_or_values(data):
    r = open_frames(data["multi"])
    with pytest.raises(ValueError, match=r"no frame attribute 'rang_mm'; the frames carry .*range_mm"):
        r.select(rang_mm=(300, 400))
    with pytest.raises(ValueError, match=r"unknown channel 'depth\.X' \(no frame holds it\); the frames hold Y, R, G, B, "
                                         r"depth\.Z, coc_px"):
        r.select(channels=["Y", "depth.X"])
    with pytest.raises(ValueError, match=r"no frame matches texture='gras' .*texture: '.*dots\.png', '.*grain\.png'"):
        r.select(texture="gras")
    with pytest.raises(ValueError, match=r"no frame matches range_mm=\(700.0, 900.0\) .*range_mm: 300, 400, 500, 600"):
        r.select(range_mm=(700.0, 900.0))
    with pytest.raises(ValueError, match=r"range_mm=\(300, 400, 500\): a tuple is a closed interval"):
        r.select(range_mm=(300, 400, 500))
    with pytest.raises(ValueError, match="unknown channel 'Y_a'"):
        r.as_arrays("Y_a")
    with pytest.raises(IndexError, match="sample 8 out of range"):
        r[8]


def test_as_arrays_stacks_one_channel_in_frame_order(data):
    r = open_frames(data["multi"]).select(texture=data["textures"][0])
    images, truths = r.as_arrays("coc_px")
    assert images.shape == (4, 40, 48) and images.dtype == np.float32
    assert [t["range_mm"] for t in truths] == [600.0, 500.0, 400.0, 300.0]
    for k, s in enumerate(r):
        assert np.array_equal(images[k], _exr(s.path)[0]["coc_px"])
    assert np.array_equal(r.as_arrays()[0], np.stack([s["Y"] for s in r]))  # default: Y
    assert r[-1].key == r.keys[3] and r[0].truth == truths[0]


def test_a_sequence_reads_by_frame_index_and_time(data):
    r = open_frames(data["seq"])
    assert r.kind == "sequence" and r.keys == [(0,), (1,), (2,)]
    late = r.select(time_s=(1e-9, None))
    assert late.keys == [(1,), (2,)]
    ttc = late.as_arrays("ttc_true_s")[0]
    for k, e in enumerate(_entries(data["seq"])[1:]):
        assert np.allclose(ttc[k], e["attributes"]["ttc_centre_s"], rtol=1e-6)  # a fronto-parallel approach


def test_a_damaged_dataset_is_refused_unless_trusted(data, tmp_path):
    root = tmp_path / "damaged"
    shutil.copytree(data["defocus"], root)
    p = root / _entries(root)[2]["path"]
    b = bytearray(p.read_bytes())
    b[-10] ^= 0xFF
    p.write_bytes(bytes(b))
    with pytest.raises(DatasetError, match=r"does not verify.*corrupt.*--trust-damaged"):
        open_frames(root)
    r = open_frames(root, trust_damaged=True)
    assert len(r) == 8 and not r.verify_result.clean


def test_not_a_dataset_and_a_null_in_the_manifest(data, tmp_path):
    with pytest.raises(DatasetError, match=r"no manifest\.json \(not a dataset folder\)"):
        open_frames(tmp_path)
    root = tmp_path / "null"
    shutil.copytree(data["seq"], root)
    m = read_manifest(root)
    m["frames"][1]["attributes"]["ttc_centre_s"] = None  # strict JSON's stand-in for a non-finite number
    write_manifest(root, m)
    r = DatasetReader(root, verify=False)
    assert math.isnan(r[1].truth["ttc_centre_s"]) and r[0].truth["ttc_centre_s"] == m["frames"][0]["attributes"][
        "ttc_centre_s"]


def test_the_format_page_names_every_key_channel_and_manifest_field(data):
    """docs/datasets.md stays true: every header key the schema requires or a frame of these datasets
    carries, every channel they hold, and every manifest key the schema knows, is on the page."""
    from pathlib import Path

    from vtcsuite.datasets import FRAME_ATTRIBUTES, MANIFEST_SCHEMA, SCENE_FRAME_ATTRIBUTES, SEQUENCE_FRAME_ATTRIBUTES

    page = (Path(__file__).resolve().parents[1] / "docs" / "datasets.md").read_text()
    keys = set(FRAME_ATTRIBUTES) | set(SEQUENCE_FRAME_ATTRIBUTES) | set(SCENE_FRAME_ATTRIBUTES)
    channels = set()
    for name in ("multi", "seq", "scene"):
        r = open_frames(data[name])
        keys |= set(r.attribute_names)
        channels |= set(r.channels)
    missing = sorted(k for k in keys | channels | set(MANIFEST_SCHEMA["properties"]) if f"`{k}`" not in page)
    assert not missing, f"docs/datasets.md does not name {missing}"

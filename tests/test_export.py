"""``vtcsuite export``: a dataset as 16-bit PNG or npz + frames.csv + export.json.

Round trips against the EXR files read with the OpenEXR binding directly: a PNG decoded with Pillow
and rescaled by the export.json's stated offset and scale is within half a quantisation step of the
EXR channel; an npz is bit-identical. The CSV is checked against the manifest read with ``json``.
Bad inputs go through the command line: exit 2, the option and value named, nothing written.
"""

import csv
import json
import re
import shutil

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from vtcsuite import __version__
from vtcsuite.cli import main
from vtcsuite.datasets import read_manifest, write_exr, write_manifest
from vtcsuite.export import PNG_MAX, export_dataset
from vtcsuite.fileio import sha256_file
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


def _rewrite(root, channels_of):
    """Rewrite every frame of ``root`` with ``channels_of(Y, attributes)`` beside Y (same header)."""
    m = read_manifest(root)
    for e in m["frames"]:
        p = root / e["path"]
        with OpenEXR.File(str(p)) as f:
            Y = np.array(f.channels()["Y"].pixels, dtype=np.float32)
        write_exr(p, Y, e["attributes"], extra_channels=channels_of(Y, e["attributes"]))
        e["sha256"] = sha256_file(p)
    write_manifest(root, m)


def _companions(Y, a):
    """R, G, B, a tilted depth ramp (mm) straddling the focus distance, and its signed CoC (px)."""
    H, W = Y.shape
    cols = np.arange(W) + 0.5
    Z = (a["range_mm"] * (1.0 + 0.6 * (cols - W / 2) / W))[None, :] * np.ones((H, 1))
    coc = a["aperture_radius_mm"] * a["focal_length_px"] * (1 / a["focus_distance_mm"] - 1 / Z)
    return {"R": 1.2 * Y, "G": Y, "B": 0.7 * Y, "depth.Z": Z, "coc_px": coc}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    base = tmp_path_factory.mktemp("export")
    tex = [_texture(base / "dots.png", 1), _texture(base / "grain.png", 2)]
    spec = parse_spec({
        "name": "export", "camera": {"resolution_px": [48, 40], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                                     "focus_distance_mm": 200.0},
        "target": {"textures": tex},
        "trajectory": {"start_mm": 600.0, "stop_mm": 250.0, "step_mm": 110.0, "speed_mm_s": 100.0},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 3, "window_fraction": 0.8}},
        source="export").check_textures()
    multi = base / "multi"
    render_dataset(spec, multi, progress=False)
    _rewrite(multi, _companions)
    inf = base / "inf"
    shutil.copytree(multi, inf)
    _rewrite(inf, lambda Y, a: {"depth.Z": np.where(np.arange(Y.shape[1]) < 3, np.inf, a["range_mm"])
                                * np.ones_like(Y)})
    seq = base / "seq"
    s = load_sequence_spec("ttc_nasa").with_overrides({
        "camera.resolution_px": [48, 32], "camera.fx_px": 56.0, "camera.fy_px": 56.0, "motion.frames": 3,
        "render.supersample": 1, "target.texture": tex[0]})
    render_sequence(s, seq, progress=False)
    scene = base / "scene"
    render_scene_dataset(parse_scene_spec({
        "name": "export_scene", "kind": "scene",
        "camera": {"resolution_px": [48, 40], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0,
                   "focus_distances_mm": [200.0, 400.0]},
        "background": {"texture": tex[1], "distance_mm": 600.0},
        "motion": {"frames": 2, "step_mm": 50.0, "speed_mm_s": 50.0},
        "render": {"renderer": "reference"}, "iqm": {"Lc": 3, "Lr": 2, "grid": [2, 2]}}, source="export_scene")
        .check_textures(), scene, progress=False)
    return {"multi": multi, "inf": inf, "seq": seq, "scene": scene, "base": base}


def _exr(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {n: np.array(c.pixels) for n, c in f.channels().items()}


def _manifest(root):
    return json.loads((root / "manifest.json").read_text())


def _rows(out):
    with open(out / "frames.csv", newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [dict(zip(rows[0], r)) for r in rows[1:]]


def _parsed(text, like):
    return type(like)(text) if isinstance(like, (int, float)) else text


def _png_round_trip(root, out, doc):
    """Per channel, the worst |decoded PNG - EXR value| over the export, in quantisation steps."""
    ch = doc["channels"]
    _, rows = _rows(out)
    assert len(rows) == len(_manifest(root)["frames"]) == doc["n_frames"]
    worst = {c: 0.0 for c in doc["channel_names"]}
    for row in rows:
        src = _exr(root / row["source"])
        for c in doc["channel_names"]:
            img = Image.open(out / row[f"file_{c}"])
            assert img.mode == "I;16"
            code = np.array(img)
            assert code.dtype == np.uint16 and code.shape == src[c].shape
            value = ch[c]["offset"] + ch[c]["scale"] * code.astype(np.float64)
            err = np.abs(value - src[c].astype(np.float64))
            assert ch[c]["quantisation_step"] == ch[c]["scale"]
            assert err.max() <= 0.5 * ch[c]["scale"] * (1 + 1e-9), (row["source"], c)
            worst[c] = max(worst[c], err.max() / ch[c]["scale"])
    return worst


def test_a_scene_dataset_round_trips_through_png(data, tmp_path):
    out = tmp_path / "scene"
    assert main(["export", str(data["scene"]), "--out", str(out)]) == 0
    doc = json.loads((out / "export.json").read_text())
    declared = _manifest(data["scene"])["frames"][0]["attributes"]["channel_list"].split(",")
    assert sorted(doc["channel_names"]) == sorted(declared) and doc["source"]["kind"] == "scene"
    worst = _png_round_trip(data["scene"], out, doc)
    assert all(w <= 0.5 + 1e-9 for w in worst.values()), worst


def test_png_round_trip_is_within_half_a_quantisation_step(data, tmp_path):
    out = tmp_path / "png"
    assert main(["export", str(data["multi"]), "--out", str(out)]) == 0
    doc = json.loads((out / "export.json").read_text())
    names = ["Y", "R", "G", "B", "depth.Z", "coc_px"]
    assert doc["channel_names"] == names and sorted(doc["channels"]) == sorted(names)
    ch = doc["channels"]
    rad = {ch[c]["scale"] for c in ("Y", "R", "G", "B")}
    assert len(rad) == 1 and all(ch[c]["offset"] == 0.0 for c in ("Y", "R", "G", "B"))  # one radiance scale
    worst = _png_round_trip(data["multi"], out, doc)
    # rounding to the nearest code, not truncation: the worst error over ~10^4 values nears half a step
    assert all(0.45 < w <= 0.5 + 1e-9 for w in worst.values()), worst
    # the signed CoC: code 32768 is exactly zero, and both signs occur in this focus-straddling ramp
    assert ch["coc_px"]["offset"] + 32768 * ch["coc_px"]["scale"] == 0.0
    assert ch["coc_px"]["min"] < 0 < ch["coc_px"]["max"]
    # the full code range is used: the largest radiance and the depth span map to 0 and 65535
    assert ch["depth.Z"]["offset"] == ch["depth.Z"]["min"]
    assert np.isclose(ch["depth.Z"]["offset"] + PNG_MAX * ch["depth.Z"]["scale"], ch["depth.Z"]["max"], rtol=1e-12)
    m = _manifest(data["multi"])
    assert doc["source"]["content_digest"] == m["content_digest"] and doc["source"]["path"] == str(data["multi"])
    assert doc["vtcsuite_version"] == __version__ and doc["export_format"] == "png" and doc["n_frames"] == len(m["frames"])


def test_csv_rows_are_the_manifest_attributes(data, tmp_path):
    out = tmp_path / "npz"
    r = export_dataset(data["multi"], out, fmt="npz", channels=["coc_px", "Y"])
    entries = _manifest(data["multi"])["frames"]
    header, rows = _rows(out)
    attrs = list(entries[0]["attributes"])
    assert header == ["source", "file", *attrs]
    assert len(rows) == len(entries) == r["n_frames"]
    for row, e in zip(rows, entries):
        assert row["source"] == e["path"] and row["file"] == e["path"].removesuffix(".exr") + ".npz"
        for k, v in e["attributes"].items():
            assert _parsed(row[k], v) == v, k  # numbers written exactly


def test_npz_is_bit_identical_to_the_exr(data, tmp_path):
    for name in ("multi", "seq", "scene"):
        out = tmp_path / name
        assert main(["export", str(data[name]), "--out", str(out), "--format", "npz"]) == 0
        doc = json.loads((out / "export.json").read_text())
        _, rows = _rows(out)
        assert len(rows) == len(_manifest(data[name])["frames"])
        for row in rows:
            src = _exr(data[name] / row["source"])
            with np.load(out / row["file"]) as z:
                assert sorted(z.files) == sorted(src) == sorted(doc["channels"])
                for c in z.files:
                    assert z[c].dtype == np.float32 and z[c].tobytes() == src[c].astype(np.float32).tobytes()


def test_channels_option_and_overwrite(data, tmp_path):
    out = tmp_path / "sel"
    assert main(["export", str(data["seq"]), "--out", str(out), "--channels", "ttc_true_s"]) == 0
    header, _ = _rows(out)
    assert [c for c in header if c.startswith("file")] == ["file_ttc_true_s"]
    assert sorted(p.name for p in out.rglob("*.png")) == [f"{i:04d}.ttc_true_s.png" for i in range(3)]
    assert main(["export", str(data["seq"]), "--out", str(out), "--channels", "Y,ttc_true_s", "--overwrite"]) == 0
    assert json.loads((out / "export.json").read_text())["channels"].keys() == {"Y", "ttc_true_s"}


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else None


@pytest.mark.parametrize("case", ["not-a-dataset", "a-file", "unknown-channel", "empty-channels", "bad-format",
                                  "non-empty-out", "out-inside-dataset", "non-finite-png", "damaged"])
def test_bad_input_exits_2_and_writes_nothing(data, tmp_path, capsys, case):
    ds, out = data["multi"], tmp_path / "out"
    before = None
    if case == "not-a-dataset":
        ds = tmp_path / "empty"
        ds.mkdir()
        want = r"dir '.*empty': no manifest\.json \(not a dataset folder\)"
    elif case == "a-file":
        ds = tmp_path / "x.exr"
        ds.write_bytes(b"x")
        want = "not a dataset folder"
    elif case == "unknown-channel":
        extra, want = ["--channels", "Y,depth.X"], "--channels: .*unknown channel 'depth.X'.*the frames hold Y, R"
    elif case == "empty-channels":
        extra, want = ["--channels", ", ,"], "--channels ', ,' names no channel"
    elif case == "bad-format":
        extra, want = ["--format", "tiff"], "--format: invalid choice: 'tiff'"
    elif case == "non-empty-out":
        out.mkdir()
        (out / "keep.txt").write_text("mine")
        want = "holds files the suite did not write, e.g. 'keep.txt'"
    elif case == "out-inside-dataset":
        out = ds / "export"
        want = "lies inside the input dataset"
    elif case == "non-finite-png":
        ds, want = data["inf"], "channel 'depth.Z' holds 120 non-finite values.*--format npz"
    elif case == "damaged":
        ds = tmp_path / "damaged"
        shutil.copytree(data["multi"], ds)
        (ds / _manifest(ds)["frames"][0]["path"]).write_bytes(b"garbage")
        want = "does not verify.*--trust-damaged"
    args = ["export", str(ds), "--out", str(out)] + (extra if case in ("unknown-channel", "empty-channels", "bad-format")
                                                     else [])
    before = _listing(out)
    before_ds = _listing(ds) if ds.is_dir() else None
    assert main(args) == 2
    err = capsys.readouterr().err
    assert re.search(want, err), err
    assert _listing(out) == before  # nothing written: not even the folder
    if before_ds is not None:
        assert _listing(ds) == before_ds


def test_exporting_a_generated_set_one_format_at_a_time_says_which_format_takes_a_set(tmp_path, capsys):
    """`vtcsuite export SETDIR` (default PNG) of a set `vtcsuite generate` made: refused, saying it is a set and
    that --format shards exports one, not only that there is no manifest.json (a new user's trial)."""
    sset = tmp_path / "set"
    sset.mkdir()
    (sset / "generate.json").write_text('{"format": "vtcsuite-generate/1", "scenes": []}')
    assert main(["export", str(sset), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "a set of scenes" in err and "--format shards exports a whole set" in err
    assert not (tmp_path / "x").exists()

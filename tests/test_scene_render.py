"""Scene datasets end to end (kind = "scene"): render, verify, read the companion channels, analyse,
refuse bad input without writing, resume; every channel checked against an independent route."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.cli import main
from vtcsuite.datasets import open_scene, read_exr, scene_frame_truth, verify_dataset
from vtcsuite.imaging import luminance
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.geometry import pixel_rays
from vtcsuite.scenes.scene import load_scene_spec
from vtcsuite.scenes.spec import parse_spec


def to_toml(d: dict) -> str:
    """TOML of a spec dict: scalars, tables, and arrays of tables (a list of dicts)."""
    val = json.dumps
    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, (dict, list))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {val(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


OCCLUSION = {
    "name": "occ", "kind": "scene",
    "camera": {"resolution_px": [40, 32], "fov_x_deg": 30.0, "aperture_radius_mm": 4.0, "focus_distance_mm": 200.0},
    "background": {"texture": "noise_b100", "distance_mm": 600.0},
    "occluders": [{"texture": "pebbles", "distance_mm": 250.0, "size_mm": [30.0, 30.0], "centre_mm": [-8.0, 2.0]}],
    "render": {"spp": 8, "seed": 4},
    "iqm": {"Lc": 2, "Lr": 2, "grid": [2, 2]},
}


def write_spec(tmp_path, d, name="scene.toml") -> str:
    p = tmp_path / name
    p.write_text(to_toml(d))
    return str(p)


def render(tmp_path, d, out="ds", **kw) -> Path:
    """Render spec dict ``d`` in this process (no worker start-up: seconds saved per test)."""
    from vtcsuite.render.scene import render_scene_dataset

    spec = load_scene_spec(write_spec(tmp_path, d, f"{out}.toml"))
    render_scene_dataset(spec, tmp_path / out, progress=False, in_process=True, **kw)
    return tmp_path / out


@pytest.fixture(scope="module")
def occlusion_dataset(tmp_path_factory, mitsuba_variant):
    return render(tmp_path_factory.mktemp("occ"), OCCLUSION)


def test_occlusion_dataset_verifies_and_holds_every_channel(occlusion_dataset):
    r = verify_dataset(occlusion_dataset)
    assert r.clean, r.lines()
    spec, frames, m = open_scene(occlusion_dataset)
    assert m["kind"] == "scene" and len(frames) == 1 and [p["name"] for p in m["plates"]] == ["background",
                                                                                             "occluders[0]"]
    (_, path, attrs), = frames
    ch, header = read_exr(path, channels=("Y", "Y_a", "Y_b", "depth.Z", "coc_px", "aif.Y"))
    np.testing.assert_array_equal(ch["Y"], (0.5 * (ch["Y_a"] + ch["Y_b"])).astype(np.float32))
    assert header["channel_list"] == "Y,depth.Z,coc_px,aif.Y,Y_a,Y_b" and header["aif_source"] == "reference"
    # depth: an independent ray-plate loop at random pixels (the channel comes from the vectorised map)
    rng = np.random.default_rng(0)
    plates = spec.plates()
    W, H, f = spec.width_px, spec.height_px, spec.focal_length_px
    for r_, c_ in zip(rng.integers(0, H, 60), rng.integers(0, W, 60)):
        d = pixel_rays(W, H, f, cols=np.array([c_ + 0.5]), rows=np.array([r_ + 0.5]))[0]
        hits = []
        for p in plates:
            n = np.asarray(p.rotation)[:, 2]
            t = n.dot(p.centre_mm) / n.dot(d)
            q = t * d - np.asarray(p.centre_mm)
            if abs(q.dot(np.asarray(p.rotation)[:, 0])) <= p.half_size_mm[0] and \
                    abs(q.dot(np.asarray(p.rotation)[:, 1])) <= p.half_size_mm[1]:
                hits.append(t)
        assert ch["depth.Z"][r_, c_] == pytest.approx(min(hits), rel=1e-6)  # float32 channel
    # the occluder shows: depth 250 mm where it is, 600 mm elsewhere
    assert set(np.unique(ch["depth.Z"])) == {np.float32(250.0), np.float32(600.0)}
    # CoC: the formula on the depth channel, signed (> 0: both surfaces are behind R0 = 200 mm)
    k = spec.camera_k_px_mm
    np.testing.assert_allclose(ch["coc_px"], k * (1 / 200.0 - 1 / ch["depth.Z"].astype(np.float64)), rtol=1e-6)
    assert ch["coc_px"].min() > 0
    # header = manifest entry = what the spec implies
    want = scene_frame_truth(spec, 0, 0, spec_digest=spec.digest)
    for key, v in want.items():
        assert attrs[key] == v, key


def test_tampered_frame_and_header_are_caught(occlusion_dataset, tmp_path):
    ds = tmp_path / "copy"
    shutil.copytree(occlusion_dataset, ds)
    m = json.loads((ds / "manifest.json").read_text())
    frame = ds / m["frames"][0]["path"]
    data = bytearray(frame.read_bytes())
    data[-10] ^= 0xFF
    frame.write_bytes(bytes(data))
    r = verify_dataset(ds)
    assert r.corrupt == [m["frames"][0]["path"]]
    # the spec edited after rendering (an occluder moved) is caught by the digest and the ground truth
    ds2 = tmp_path / "copy2"
    shutil.copytree(occlusion_dataset, ds2)
    m["spec"]["occluders"][0]["distance_mm"] = 260.0
    (ds2 / "manifest.json").write_text(json.dumps(m))
    lines = "\n".join(verify_dataset(ds2).lines())
    assert "content_digest" in lines and "spec_digest" in lines
    assert "occluders[0]" in lines or "depth_min_mm" in lines  # the ground truth the spec now implies differs


def test_focal_stack_slices_in_headers_and_manifest(tmp_path, mitsuba_variant):
    d = {**OCCLUSION, "name": "stack",
         "camera": {**OCCLUSION["camera"], "focus_distance_mm": None, "focus_distances_mm": [150.0, 250.0, 800.0]},
         "render": {"spp": 4, "split_halves": False}}
    d["camera"] = {k: v for k, v in d["camera"].items() if v is not None}
    render(tmp_path, d)
    assert verify_dataset(tmp_path / "ds").clean
    spec, frames, m = open_scene(tmp_path / "ds")
    assert [k for k, _, _ in frames] == [(0, 0), (0, 1), (0, 2)]
    assert [a["focus_distance_mm"] for _, _, a in frames] == [150.0, 250.0, 800.0]
    at_plate = []
    for (_, j), path, attrs in frames:
        ch, header = read_exr(path, channels=("Y", "depth.Z", "coc_px"))
        assert header["focus_distance_mm"] == attrs["focus_distance_mm"]
        at_plate.append(float(ch["coc_px"][ch["depth.Z"] == np.float32(250.0)][0]))
    # the plate (250 mm) is behind the 150 mm focus, on the 250 mm one, in front of the 800 mm one
    assert at_plate[0] > 0 and at_plate[1] == pytest.approx(0, abs=1e-4) and at_plate[2] < 0


def test_reference_scene_frame_equals_the_paper_reference(tmp_path):
    """A still fronto-parallel plane rendered by the scene kind's reference = render_reference of the
    equivalent defocus spec (a second, older code path)."""
    d = {**OCCLUSION, "name": "ref", "occluders": [], "render": {"renderer": "reference"},
         "background": {"texture": "pebbles", "distance_mm": 500.0, "texel_mm": 0.25}}
    d.pop("occluders")
    assert main(["render", write_spec(tmp_path, d), "--out", str(tmp_path / "ds"), "--quiet"]) == 0
    spec, frames, _ = open_scene(tmp_path / "ds")
    Y, header = read_exr(frames[0][1])
    assert header["renderer_name"] == "reference" and header["aif_source"] == "reference"
    plate = spec.plates()[0]
    paper = parse_spec({"name": "p", "camera": OCCLUSION["camera"],
                        "target": {"textures": ["pebbles"], "texel_mm": 0.25, "size_mm": 2 * plate.half_size_mm[0]},
                        "trajectory": {"start_mm": 500.0, "stop_mm": 400.0, "step_mm": 100.0, "speed_mm_s": 1.0},
                        "render": {"renderer": "reference"}, "iqm": {"window_fraction": 0.5}})
    ref = render_reference(paper, __import__("vtcsuite.scenes.textures", fromlist=["x"]).load_texture_image("pebbles"),
                           500.0, tiling="repeat")
    np.testing.assert_allclose(Y, ref, rtol=2e-6, atol=2e-7)


def test_colour_texture_gives_rgb_beside_y(tmp_path, mitsuba_variant):
    from PIL import Image

    rng = np.random.default_rng(3)
    img = (rng.uniform(0.1, 0.9, (40, 40, 3)) * 255).astype(np.uint8)
    png = tmp_path / "colour.png"
    Image.fromarray(img).save(png)
    d = {**OCCLUSION, "name": "rgb", "render": {"spp": 4, "split_halves": False}}
    d["occluders"] = [{**OCCLUSION["occluders"][0], "texture": str(png), "tiling": "mirror"}]
    render(tmp_path, d)
    _, frames, _ = open_scene(tmp_path / "ds")
    names = ("Y", "R", "G", "B", "aif.Y", "aif.R", "aif.G", "aif.B")
    ch, header = read_exr(frames[0][1], channels=names)
    assert header["channel_list"].split(",") == ["Y", "R", "G", "B", "depth.Z", "coc_px", "aif.Y", "aif.R", "aif.G",
                                                 "aif.B"]
    for pre in ("", "aif."):
        rgb = np.stack([ch[pre + c] for c in "RGB"], axis=-1)
        np.testing.assert_allclose(ch[pre + "Y"], luminance(rgb), rtol=1e-6, atol=1e-7)
    assert not np.allclose(ch["R"], ch["G"])  # colour, not grey


BAD = [
    ({"camera.focus_distances_mm": [300.0, 200.0], "camera.focus_distance_mm": None},
     "camera.focus_distances_mm must be strictly increasing"),
    ({"camera.focus_distances_mm": [], "camera.focus_distance_mm": None}, "camera.focus_distances_mm must list"),
    ({"background.size_mm": [40.0, 40.0]}, "background.size_mm = [40.0, 40.0] does not cover the view"),
    ({"occluders.0.distance_mm": 650.0}, "occluders[0].distance_mm = 650.0 is behind the background"),
    ({"output.channels": ["Y", "depth"]}, "output.channels[1] must be one of"),
    ({"render.spp": 0}, "render.spp must be >= 1, got 0"),
]


@pytest.mark.parametrize("edit, message", BAD, ids=[m.split()[0] for _, m in BAD])
def test_bad_scene_specs_exit_2_and_write_nothing(tmp_path, capsys, edit, message):
    d = json.loads(json.dumps(OCCLUSION))
    for key, v in edit.items():
        parts = key.split(".")
        node = d
        for p in parts[:-1]:
            node = node[int(p)] if p.isdigit() else node.setdefault(p, {})
        if v is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = v
    out = tmp_path / "ds"
    assert main(["render", write_spec(tmp_path, d), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("vtcsuite render: error: ") and message in err, err
    assert not out.exists()


def test_interrupted_scene_render_resumes(tmp_path, mitsuba_variant):
    from vtcsuite.render.scene import render_scene_dataset

    d = {**OCCLUSION, "name": "resume", "camera": {**OCCLUSION["camera"], "resolution_px": [32, 24]},
         "motion": {"frames": 4, "step_mm": 10.0, "speed_mm_s": 10.0}, "render": {"spp": 2, "split_halves": False},
         "iqm": {"Lc": 1, "Lr": 1, "grid": [2, 2]}}
    spec = load_scene_spec(write_spec(tmp_path, d))
    s1 = render_scene_dataset(spec, tmp_path / "ds", progress=False, max_frames=2, in_process=True)
    assert s1["rendered"] == 2 and not verify_dataset(tmp_path / "ds").clean
    first = {p.name: p.read_bytes() for p in (tmp_path / "ds" / "frames").iterdir()}
    s2 = render_scene_dataset(spec, tmp_path / "ds", progress=False, in_process=True)
    assert (s2["rendered"], s2["skipped"]) == (2, 2) and verify_dataset(tmp_path / "ds").clean
    for name, data in first.items():  # kept frames untouched
        assert (tmp_path / "ds" / "frames" / name).read_bytes() == data


def test_moving_scene_analysis_per_window(tmp_path, capsys):
    """A fronto-parallel plane approached (reference renderer, noise-free): every window sees the plane's
    range, so the per-window theory is the closed-form VTC of the plane's distance."""
    from vtcsuite.analysis.cues import vtc

    d = {**OCCLUSION, "name": "moving", "camera": {**OCCLUSION["camera"], "resolution_px": [48, 48],
                                                   "aperture_radius_mm": 12.0},
         "background": {"texture": "noise_b100", "distance_mm": 700.0}, "render": {"renderer": "reference"},
         "motion": {"frames": 12, "step_mm": 30.0, "speed_mm_s": 30.0}}
    d.pop("occluders")
    ds = tmp_path / "ds"
    assert main(["render", write_spec(tmp_path, d), "--out", str(ds), "--quiet"]) == 0
    assert main(["analyze", str(ds)]) == 0
    a = json.loads((ds / "analysis.json").read_text())
    assert a["kind"] == "scene" and len(a["slices"]) == 1 and len(a["slices"][0]["results"]) == 4
    R = 700.0 - 30.0 * np.arange(12)
    for w in a["slices"][0]["results"]:
        np.testing.assert_allclose(w["Z_mm"], R, rtol=1e-12)
        np.testing.assert_allclose(w["vtc_theory"], vtc(R, -30.0, 200.0), rtol=1e-12)
    assert "window" in capsys.readouterr().out

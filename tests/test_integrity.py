"""Datasets that cannot lie: the integrity chain and its corruption matrix.

A tiny reference-renderer dataset (56x48 px, 2 textures x 6 frames) and a tiny sequence (64x48 px,
6 frames) are rendered once; every case copies one, damages it in one way, and checks that
``verify`` reports it (naming the field or frame) and that ``analyze`` / ``ttc`` refuse it with
exit 2 unless ``--trust-damaged`` is given. Manifest damage comes in up to three strengths:
``naive`` (the edit alone: the content digest no longer matches), ``forged`` (the content digest
recomputed, so only the semantic checks can catch it) and ``forged_spec`` (the spec digest
recomputed too, so only the frame headers can tell).
"""

import copy
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from vtcsuite.analysis.pipeline import analyze_dataset, load_analysis
from vtcsuite.cli import EXIT_DAMAGED, main
from vtcsuite.datasets import (
    analysis_output,
    MANIFEST_SCHEMA,
    DatasetError,
    check_analysis_matches,
    manifest_content_digest,
    open_dataset,
    read_exr,
    read_exr_header,
    read_manifest,
    remove_derived_outputs,
    stamp_manifest,
    verify_dataset,
    verify_sequence,
    write_exr,
)
from vtcsuite.fileio import sha256_file, write_json_atomic
from vtcsuite.outputs import ForeignFileError
from vtcsuite.render.job import render_dataset
from vtcsuite.render.sequence import render_sequence
from vtcsuite.scenes.sequence import load_sequence_spec, parse_sequence_spec
from vtcsuite.scenes.spec import parse_spec

TINY = {
    "name": "tiny",
    "camera": {"resolution_px": [56, 48], "fov_x_deg": 30.0, "aperture_radius_mm": 8.0, "focus_distance_mm": 200.0},
    "target": {"textures": ["grass", "noise_b100"]},
    "trajectory": {"start_mm": 900.0, "stop_mm": 250.0, "step_mm": 120.0, "speed_mm_s": 100.0},
    "render": {"renderer": "reference"},
    "iqm": {"Lc": 3, "Lr": 3, "window_fraction": 0.8},
}

#: Every case run, with what verify and the readers did (counted in the line the module prints at its end).
RESULTS = []


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    out = tmp_path_factory.mktemp("pristine") / "ds"
    render_dataset(parse_spec(TINY, source="tiny"), out, progress=False)
    return out


@pytest.fixture(scope="module")
def pristine_seq(tmp_path_factory):
    out = tmp_path_factory.mktemp("pristine_seq") / "seq"
    s = load_sequence_spec("ttc_nasa").with_overrides({
        ("camera", "resolution_px"): [64, 48], ("camera", "fx_px"): 75.0, ("camera", "fy_px"): 75.0,
        ("motion", "frames"): 6, ("render", "supersample"): 1})
    render_sequence(s, out, progress=False)
    return out


def _copy(src, tmp_path, name="ds"):
    dst = tmp_path / name
    shutil.copytree(src, dst)
    return dst


def _load(root):
    return json.loads((Path(root) / "manifest.json").read_text())


def _save(root, m, *, strength="naive"):
    """Write an edited manifest: ``naive`` keeps the stale content digest; ``forged`` recomputes it;
    ``forged_spec`` recomputes the spec digest from the edited spec too."""
    if strength == "forged_spec":
        parse = parse_sequence_spec if m.get("kind") == "sequence" else parse_spec
        m["spec_digest"] = parse(m["spec"], source="forged").digest
    if strength in ("forged", "forged_spec"):
        stamp_manifest(m)
    (Path(root) / "manifest.json").write_text(json.dumps(m, indent=1))


def _frame(m, texture, index):
    return next(e for e in m["frames"] if e["attributes"].get("texture") == texture
                and e["attributes"]["frame_index"] == index)


def _seq_frame(m, index):
    return next(e for e in m["frames"] if e["attributes"]["frame_index"] == index)


# -- manifest edits: (name, function(root), strengths, text the report must contain) -------------
def _set_spec(table, key, value):
    def edit(root, strength):
        m = _load(root)
        m["spec"][table][key] = value
        _save(root, m, strength=strength)
    return edit


def _set_attr(key, value, texture="grass", index=2):
    def edit(root, strength):
        m = _load(root)
        _frame(m, texture, index)["attributes"][key] = value
        _save(root, m, strength=strength)
    return edit


def _set_beta(root, strength):
    m = _load(root)
    m["textures"]["grass"]["beta"] = round(m["textures"]["grass"]["beta"] + 0.5, 3)
    _save(root, m, strength=strength)


def _remove_entry(root, strength):
    m = _load(root)
    m["frames"].remove(_frame(m, "grass", 3))
    _save(root, m, strength=strength)


def _duplicate_entry(root, strength):
    m = _load(root)
    m["frames"].insert(4, copy.deepcopy(_frame(m, "grass", 3)))
    _save(root, m, strength=strength)


def _swap_paths(root, strength):
    m = _load(root)
    a, b = _frame(m, "grass", 1), _frame(m, "grass", 2)
    a["path"], b["path"] = b["path"], a["path"]
    _save(root, m, strength=strength)


def _bad_checksum(root, strength):
    m = _load(root)
    e = _frame(m, "noise_b100", 0)
    e["sha256"] = ("0" if e["sha256"][0] != "0" else "1") + e["sha256"][1:]
    _save(root, m, strength=strength)


def _bad_content_digest(root, strength):
    m = _load(root)
    m["content_digest"] = "f" * 64
    _save(root, m)


N, F, FS = ("naive",), ("naive", "forged"), ("naive", "forged", "forged_spec")
MANIFEST_CASES = [
    # the issue's own example: spec focus distance 200 -> 100 in manifest.json
    ("spec.camera.focus_distance_mm", _set_spec("camera", "focus_distance_mm", 100.0), FS, "focus_distance_mm"),
    ("spec.iqm.Lc", _set_spec("iqm", "Lc", 2), FS, "spec_digest"),
    ("spec.trajectory.speed_mm_s", _set_spec("trajectory", "speed_mm_s", 150.0), FS, "time_s"),
    ("textures.grass.beta", _set_beta, F, "beta"),
    ("frame range_mm", _set_attr("range_mm", 650.0), F, "range_mm"),
    ("frame range_rate_mm_s", _set_attr("range_rate_mm_s", -120.0), F, "range_rate_mm_s"),
    ("frame blur_radius_px", _set_attr("blur_radius_px", 1.5), F, "blur_radius_px"),
    ("frame time_s", _set_attr("time_s", 2.0), F, "time_s"),
    ("frame list: entry removed", _remove_entry, F, "not listed in the manifest"),
    ("frame list: entry duplicated", _duplicate_entry, F, "more than once"),
    ("frame list: paths reordered", _swap_paths, F, "is listed with path"),
    ("frame checksum", _bad_checksum, F, "sha256"),
    ("content_digest", _bad_content_digest, N, "content_digest"),
]


# -- frame byte edits: (name, function(root), readable, text) -------------------------------------
def _first_files(root, n=2):
    return sorted((Path(root) / "frames" / "grass").glob("*.exr"))[:n]


def _header_changed(root):
    """A frame rewritten with another range_mm in its header, its checksum (and digest) updated."""
    m = _load(root)
    e = _frame(m, "grass", 2)
    p = Path(root) / e["path"]
    Y, attrs = read_exr(p)
    write_exr(p, Y, {k: v for k, v in attrs.items() if k in e["attributes"]} | {"range_mm": 612.5})
    e["sha256"] = sha256_file(p)
    _save(root, m, strength="forged")


def _flip_pixel_bytes(root):
    p = _first_files(root)[1]
    b = bytearray(p.read_bytes())
    for k in range(len(b) - 40, len(b) - 8):
        b[k] ^= 0xFF
    p.write_bytes(bytes(b))


def _truncate(root):
    p = _first_files(root)[1]
    p.write_bytes(p.read_bytes()[:200])


def _swap_files(root):
    a, b = _first_files(root)
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)


def _swap_files_and_checksums(root):
    """Two frames' files swapped and their checksums swapped to match: only the headers tell."""
    _swap_files(root)
    m = _load(root)
    a, b = _frame(m, "grass", 0), _frame(m, "grass", 1)
    a["sha256"], b["sha256"] = b["sha256"], a["sha256"]
    _save(root, m, strength="forged")


def _stray_file(root):
    shutil.copy(_first_files(root)[0], Path(root) / "frames" / "grass" / "099_R0100.00mm.exr")


def _stale_temp(root):
    (Path(root) / "frames" / "grass" / ".000_R0900.00mm.exr.k3j2x9ab.vtcsuite.tmp").write_bytes(b"half a frame")


FILE_CASES = [
    ("header attribute changed, checksum updated", _header_changed, True, "range_mm"),
    ("pixel bytes flipped", _flip_pixel_bytes, True, "sha256"),
    ("truncated file", _truncate, False, "sha256"),
    ("file swapped with another frame's", _swap_files, True, "sha256"),
    ("files and checksums swapped", _swap_files_and_checksums, True, "frame header"),
    ("extra stray file", _stray_file, True, "stray file"),
    ("stale temporary file", _stale_temp, True, "stale temporary file"),
]


def _manifest_params():
    return [pytest.param(f, s, text, id=f"{name} [{s}]") for name, f, strengths, text in MANIFEST_CASES
            for s in strengths]


def _readable(root):
    """Whether every frame file the manifest lists can still be decoded (so a forensic analysis can
    run): decoded here directly, independently of verify."""
    for e in _load(root)["frames"]:
        try:
            read_exr(Path(root) / e["path"])
        except (DatasetError, OSError):
            return False
    return True


def _check_caught_and_refused(root, text, capsys, *, case, analyze_cmd):
    readable = _readable(root)
    r = verify_dataset(root)
    assert not r.clean, f"verify missed {case}"
    assert any(text in line for line in r.lines()), (text, r.lines())
    assert main(["verify", str(root)]) == EXIT_DAMAGED
    out = capsys.readouterr()
    assert text in out.out
    assert main(analyze_cmd(root)) == 2
    err = capsys.readouterr().err
    assert "does not verify" in err and "--trust-damaged" in err
    trusted = main(analyze_cmd(root) + ["--trust-damaged"])
    capsys.readouterr()
    assert trusted == (0 if readable else 2)
    RESULTS.append((case, True, True, trusted == 0, readable))


def _analyze_cmd(root):
    return ["analyze", str(root)]


@pytest.mark.parametrize("edit,strength,text", _manifest_params())
def test_manifest_corruption_is_caught_and_refused(pristine, tmp_path, capsys, edit, strength, text, request):
    root = _copy(pristine, tmp_path)
    edit(root, strength)
    _check_caught_and_refused(root, text, capsys, case=request.node.callspec.id, analyze_cmd=_analyze_cmd)


@pytest.mark.parametrize("damage,readable,text", [pytest.param(f, rd, t, id=n) for n, f, rd, t in FILE_CASES])
def test_frame_corruption_is_caught_and_refused(pristine, tmp_path, capsys, damage, readable, text, request):
    root = _copy(pristine, tmp_path)
    damage(root)
    _check_caught_and_refused(root, text, capsys, case=request.node.callspec.id, analyze_cmd=_analyze_cmd)
    assert _readable(root) == readable


def test_issue_example_focus_distance_names_expected_and_found(pristine, tmp_path):
    """focus_distance_mm 200 -> 100 in manifest.json, digests forged: every frame's ground truth
    contradicts the edited spec, and the lines say which value was expected and which found."""
    root = _copy(pristine, tmp_path)
    _set_spec("camera", "focus_distance_mm", 100.0)(root, "forged_spec")
    lines = verify_dataset(root).problems
    assert any("focus_distance_mm = 200.0 in the manifest entry, the spec implies 100.0" in x for x in lines), lines
    assert any("spec_digest" in x and "the spec implies" in x for x in lines)
    with pytest.raises(DatasetError, match="does not verify"):
        analyze_dataset(root, write=False)


# -- sequences ------------------------------------------------------------------------------------
def _seq_set_spec(root, strength):
    m = _load(root)
    m["spec"]["motion"]["dt_s"] = 0.5 * m["spec"]["motion"]["dt_s"]
    _save(root, m, strength=strength)


def _seq_set_Z0(root, strength):
    m = _load(root)
    _seq_frame(m, 3)["attributes"]["Z0_mm"] += 25.0
    _save(root, m, strength=strength)


def _seq_flip(root):
    p = Path(root) / "frames" / "0002.exr"
    b = bytearray(p.read_bytes())
    for k in range(len(b) - 40, len(b) - 8):
        b[k] ^= 0xFF
    p.write_bytes(bytes(b))


SEQUENCE_CASES = [
    *[pytest.param(_seq_set_spec, s, "time_s", True, id=f"motion.dt_s [{s}]") for s in FS],
    *[pytest.param(_seq_set_Z0, s, "Z0_mm", True, id=f"frame Z0_mm [{s}]") for s in F],
    pytest.param(lambda r, s: _seq_flip(r), None, "sha256", False, id="pixel bytes flipped"),
    pytest.param(lambda r, s: _seq_pixel_changed(r), None, "sha256", True, id="pixel value changed, file rewritten"),
    pytest.param(lambda r, s: _truncate_seq(r), None, "sha256", False, id="truncated file"),
    pytest.param(lambda r, s: (Path(r) / "frames" / ".0001.exr.x1abcdef.vtcsuite.tmp").write_bytes(b"x"), None,
                 "stale temporary file", True, id="stale temporary file"),
]


def _seq_pixel_changed(root):
    """One pixel of frame 2 brightened, the EXR rewritten whole (a valid file; its checksum is stale)."""
    p = Path(root) / "frames" / "0002.exr"
    ch, attrs = read_exr(p, channels=("Y", "ttc_true_s"))
    Y = ch["Y"].copy()
    Y[10, 10] += 0.25
    entry_keys = set(_seq_frame(_load(root), 2)["attributes"])
    write_exr(p, Y, {k: v for k, v in attrs.items() if k in entry_keys}, extra_channels={"ttc_true_s": ch["ttc_true_s"]})


def _truncate_seq(root):
    p = Path(root) / "frames" / "0004.exr"
    p.write_bytes(p.read_bytes()[:150])


@pytest.mark.parametrize("edit,strength,text,readable", SEQUENCE_CASES)
def test_sequence_corruption_is_caught_and_refused(pristine_seq, tmp_path, capsys, edit, strength, text, readable,
                                                   request):
    root = _copy(pristine_seq, tmp_path, "seq")
    edit(root, strength)
    missing, corrupt = verify_sequence(root)  # the old interface still works: damaged bytes show there too
    assert corrupt == (["frames/0002.exr"] if "pixel" in request.node.callspec.id else
                       ["frames/0004.exr"] if "truncated" in request.node.callspec.id else []) and missing == []
    assert _readable(root) == readable
    _check_caught_and_refused(root, text, capsys, case="sequence " + request.node.callspec.id,
                              analyze_cmd=lambda r: ["ttc", str(r), "--out", str(tmp_path / "ttc_out")])


def test_pristine_datasets_verify_clean_and_fast(pristine, pristine_seq, capsys):
    for root in (pristine, pristine_seq):
        r = verify_dataset(root)
        assert r.clean and r.ok and r.problems == [] and r.n_valid == r.n_expected > 0, r.lines()
        assert main(["verify", str(root)]) == 0
    assert open_dataset(pristine).verify() == ([], [])
    assert verify_sequence(pristine_seq) == ([], [])
    m = read_manifest(pristine)
    assert m["content_digest"] == manifest_content_digest(m)
    # Headers only: 70 reads of a small frame's header stay far below a second.
    files = sorted(Path(pristine).rglob("*.exr"))
    t0 = time.perf_counter()
    for k in range(70):
        read_exr_header(files[k % len(files)])
    assert time.perf_counter() - t0 < 1.0
    # Every header agrees with its manifest entry (to float32) on every frame attribute.
    for f in open_dataset(pristine):
        h = read_exr_header(f.path)
        assert h["spec_digest"] == f.attributes["spec_digest"]
        assert np.float32(h["range_mm"]) == np.float32(f.attributes["range_mm"])


def test_trusted_analysis_is_flagged_and_clean_analysis_records_the_digest(pristine, tmp_path):
    root = _copy(pristine, tmp_path)
    a = analyze_dataset(root)
    assert a["dataset_verified"] is True and a["dataset_content_digest"] == read_manifest(root)["content_digest"]
    _stale_temp(root)
    b = analyze_dataset(root, write=False, trust_damaged=True)
    assert b["dataset_verified"] is False


# -- schemas --------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["spec", "frames", "spec_digest", "texel"])
def test_manifest_missing_key_is_a_clear_error(pristine, tmp_path, capsys, key):
    root = _copy(pristine, tmp_path)
    m = _load(root)
    del m[key]
    _save(root, m)
    with pytest.raises(DatasetError, match=f"manifest.json: manifest lacks the key '{key}'"):
        read_manifest(root)
    assert main(["analyze", str(root)]) == 2 and f"lacks the key '{key}'" in capsys.readouterr().err
    assert main(["verify", str(root)]) == EXIT_DAMAGED and f"lacks the key '{key}'" in capsys.readouterr().out


def test_manifest_frame_attribute_missing_is_a_clear_error(pristine, tmp_path):
    root = _copy(pristine, tmp_path)
    m = _load(root)
    del m["frames"][3]["attributes"]["range_mm"]
    _save(root, m)
    with pytest.raises(DatasetError, match=r"lacks the key 'frames\[3\].attributes.range_mm'"):
        read_manifest(root)
    assert MANIFEST_SCHEMA["$schema"].endswith("2020-12/schema")


def test_analysis_missing_key_is_a_clear_error(pristine, tmp_path):
    root = _copy(pristine, tmp_path)
    analyze_dataset(root)
    d = json.loads((root / "analysis.json").read_text())
    del d["textures"]["grass"]["vtc_theory"]
    (root / "analysis.json").write_text(json.dumps(d))
    with pytest.raises(DatasetError, match=r"analysis.json: analysis lacks the key 'textures.grass.vtc_theory'"):
        load_analysis(root)


# -- report: the analysis must come from the dataset it names; a reference must match it ----------
def test_report_refuses_a_stale_analysis_and_a_mismatched_reference(pristine, tmp_path, capsys):
    root = _copy(pristine, tmp_path)
    analyze_dataset(root)
    a = load_analysis(root)
    check_analysis_matches(root, a)  # matches: no error
    ref = _copy(pristine, tmp_path, "ref")
    analyze_dataset(ref)
    check_analysis_matches(root, a, reference_dir=ref, reference=load_analysis(ref))
    # the dataset re-rendered with another spec: the old analysis no longer belongs to it
    other = _copy(pristine, tmp_path, "other")
    other_spec = parse_spec({**TINY, "trajectory": {**TINY["trajectory"], "step_mm": 100.0}}, source="other")
    shutil.rmtree(other)
    render_dataset(other_spec, other, progress=False)
    analyze_dataset(other)
    shutil.copy(root / "analysis.json", other / "analysis.json")
    with pytest.raises(DatasetError, match="run `vtcsuite analyze"):
        check_analysis_matches(other, load_analysis(other))
    assert main(["report", str(other), "--out", str(tmp_path / "rep")]) == 2
    assert "run `vtcsuite analyze" in capsys.readouterr().err
    assert not (tmp_path / "rep").exists()  # refused before anything was written
    # the copied analysis.json is the user's now: analyze does not replace it, and analyses anew once it is moved
    with pytest.raises(ForeignFileError, match="analysis.json changed since the suite wrote it"):
        analyze_dataset(other)
    (other / "analysis.json").unlink()
    # a reference with other frames (ranges)
    analyze_dataset(other)
    with pytest.raises(DatasetError, match="--reference .* has frames at"):
        check_analysis_matches(root, a, reference_dir=other, reference=load_analysis(other))
    # a reference with other textures
    tex_spec = parse_spec({**TINY, "target": {"textures": ["grass", "checker"]}}, source="tex")
    tex = tmp_path / "tex"
    render_dataset(tex_spec, tex, progress=False)
    analyze_dataset(tex)
    with pytest.raises(DatasetError, match="--reference .* textures"):
        check_analysis_matches(root, a, reference_dir=tex, reference=load_analysis(tex))
    # a damaged dataset is refused by report too, unless trusted
    _stale_temp(root)
    assert main(["report", str(root), "--out", str(tmp_path / "rep2")]) == 2
    assert "--trust-damaged" in capsys.readouterr().err


def test_overwrite_with_another_spec_removes_the_old_analysis_and_keeps_the_users_files(pristine, tmp_path):
    root = _copy(pristine, tmp_path)
    analyze_dataset(root)
    with analysis_output(root):
        write_json_atomic(root / "ttc.json", {})
    mine = {root / "analysis" / "my_fit.csv": "a,b\n", root / "README.txt": "my notes", root / "ttc.json.bak": "{}"}
    for p, text in mine.items():
        p.write_text(text)
    assert (root / "analysis.json").is_file() and list((root / "analysis").glob("*.csv"))
    other = parse_spec({**TINY, "trajectory": {**TINY["trajectory"], "step_mm": 100.0}}, source="other")
    render_dataset(other, root, overwrite=True, progress=False)
    assert not (root / "analysis.json").exists() and list(root.glob("analysis/*.csv")) == [root / "analysis" / "my_fit.csv"]
    assert not (root / "ttc.json").exists()
    assert {p: p.read_text() for p in mine} == mine
    assert verify_dataset(root).clean
    with analysis_output(root) as folder:
        assert remove_derived_outputs(folder) == []


def test_corruption_matrix_count(capsys):
    """The matrix's size, printed for the record: every case caught by verify and refused."""
    n_manifest = sum(len(s) for _, _, s, _ in MANIFEST_CASES)
    n = n_manifest + len(FILE_CASES) + len(SEQUENCE_CASES)
    assert n >= 40
    ran = [r for r in RESULTS]
    with capsys.disabled():
        print(f"\ncorruption matrix: {n} cases ({n_manifest} manifest, {len(FILE_CASES)} frame-file, "
              f"{len(SEQUENCE_CASES)} sequence); run here {len(ran)}, caught by verify {sum(r[1] for r in ran)}, "
              f"refused by analyze/ttc {sum(r[2] for r in ran)}, analysed with --trust-damaged "
              f"{sum(r[3] for r in ran)}")
    if ran:  # run in the same session as the matrix: everything caught
        assert len(ran) == n and all(r[1] and r[2] for r in ran)


def test_changed_texture_file_is_caught_and_blocks_resume(tmp_path):
    """A texture image edited after rendering: the dataset holds its own copy of the image, so it
    still verifies (against that copy), and a resumed render refuses to mix frames of two images
    (the spec digest covers the texture's content)."""
    import skimage.io

    img = tmp_path / "tex.png"
    rng = np.random.default_rng(3)
    skimage.io.imsave(img, (rng.random((32, 32)) * 255).astype(np.uint8), check_contrast=False)
    spec = parse_spec({**TINY, "target": {"textures": [str(img)]}}, source="file-texture")
    root = tmp_path / "ds"
    render_dataset(spec, root, progress=False, max_frames=3)
    before = verify_dataset(root)
    assert before.missing and not before.corrupt
    skimage.io.imsave(img, (rng.random((32, 32)) * 255).astype(np.uint8), check_contrast=False)
    r = verify_dataset(root)  # the same findings (the frames not yet rendered), nothing about the texture
    assert r.problems == before.problems and r.missing == before.missing and not r.corrupt, r.problems
    respec = parse_spec({**TINY, "target": {"textures": [str(img)]}}, source="file-texture")
    with pytest.raises(DatasetError, match="different spec"):
        render_dataset(respec, root, progress=False)


def test_a_sequence_through_infinite_ttc_verifies(tmp_path):
    """The van-like sequence passes W = 0: its true TTC is infinite there. The manifest (strict JSON)
    stores null, the EXR header inf; verify must accept the pair and still catch a finite change."""
    from vtcsuite.datasets import verify_dataset
    from vtcsuite.render.sequence import render_sequence
    from vtcsuite.scenes.sequence import load_sequence_spec

    s = load_sequence_spec("ttc_van").with_overrides({"camera.resolution_px": [48, 32], "camera.fx_px": 56.0,
                                                      "camera.fy_px": 56.0, "motion.frames": 5, "motion.dt_s": 0.5,
                                                      "render.supersample": 1})
    out = tmp_path / "van"
    render_sequence(s, out, progress=False)
    m = json.loads((out / "manifest.json").read_text())
    assert any(e["attributes"]["ttc_centre_s"] is None for e in m["frames"]), "no frame with an infinite TTC"
    r = verify_dataset(out)
    assert r.ok and r.clean, r.problems

"""Moving-camera sequences of a textured plane, written as datasets with exact ground truth.

Renderer ``reference``: exact pinhole ray-plane intersection, ``supersample``^2 stratified samples
per pixel (box filter), bilinear periodic texture lookup (as Mitsuba's ``bitmap``), optional
seeded Gaussian sensor noise. Each frame's EXR holds ``Y`` and ``ttc_true_s`` (per-pixel
``-Z/W``), and header attributes for the camera intrinsics, the plane (``Z0_mm``, ``Z_X``,
``Z_Y``), the relative motion (``U_mm_s``, ``V_mm_s``, ``W_mm_s``, ``A_rad_s``, ``B_rad_s``,
``C_rad_s``) and ``ttc_centre_s``. The manifest, atomic writes, resumption and ``verify`` work as for
the defocus datasets (:mod:`vtcsuite.render.dataset`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .dataset import (DatasetError, read_exr, read_manifest, sha256_file, write_exr, write_json_atomic)
from .textures import check_texture, load_texture

__all__ = ["SEQUENCE_FORMAT", "render_sequence", "render_sequence_frame", "open_sequence", "verify_sequence"]

SEQUENCE_FORMAT = "vtcsuite-sequence/1"


def _bilinear_periodic(tex, rows, cols):
    n0, n1 = tex.shape
    r, c = rows - 0.5, cols - 0.5
    r0, c0 = np.floor(r).astype(np.int64), np.floor(c).astype(np.int64)
    fr, fc = r - r0, c - c0
    r0m, r1m = np.mod(r0, n0), np.mod(r0 + 1, n0)
    c0m, c1m = np.mod(c0, n1), np.mod(c0 + 1, n1)
    return ((1 - fr) * ((1 - fc) * tex[r0m, c0m] + fc * tex[r0m, c1m])
            + fr * ((1 - fc) * tex[r1m, c0m] + fc * tex[r1m, c1m]))


def render_sequence_frame(spec, index, *, texture=None, pose=None, truth=None):
    """``(Y, ttc_true_s)`` float32 images of frame ``index`` (reference renderer)."""
    K = spec.intrinsics
    W, H = spec.width_px, spec.height_px
    ss = spec.data["render"]["supersample"]
    O, M = pose if pose is not None else spec.poses()[index]
    gt = truth if truth is not None else spec.ground_truth()[index]
    tex = load_texture(spec.data["target"]["texture"]) if texture is None else texture
    texel = float(spec.data["target"]["texel_mm"])
    sub = (np.arange(ss) + 0.5) / ss
    ys = (np.arange(H)[:, None] + sub[None, :]).ravel()
    xs = (np.arange(W)[:, None] + sub[None, :]).ravel()
    X, Y = np.meshgrid((xs - K.xc) / K.fx, (ys - K.yc) / K.fy)  # ray directions (x~, y~, 1)
    n = M[:, 2]
    denom = n[0] * X + n[1] * Y + n[2]
    s = (n @ O) / denom  # ray parameter = camera-space depth Z
    if np.any(~(s > 0)):
        raise ValueError(f"frame {index}: the plane does not fill the view in front of the camera "
                         f"(Z0 = {gt['Z0_mm']:.1f} mm, slant {spec.data['target']['slant_deg']})")
    P = np.stack([X * s, Y * s, s], axis=-1) - O
    q = P @ M  # plane-local coordinates (mm): columns 0, 1
    n0, n1 = tex.shape
    img = _bilinear_periodic(np.asarray(tex, float), q[..., 1] / texel + 0.5 * n0, q[..., 0] / texel + 0.5 * n1)
    Y_img = img.reshape(H, ss, W, ss).mean(axis=(1, 3))
    Z_px = ((n @ O) / (n[0] * (np.arange(W)[None, :] + 0.5 - K.xc) / K.fx
                       + n[1] * (np.arange(H)[:, None] + 0.5 - K.yc) / K.fy + n[2]))
    Wv = gt["W_mm_s"]
    with np.errstate(divide="ignore"):
        ttc = np.where(Wv != 0, -Z_px / Wv, np.inf)
    noise = float(spec.data["render"]["noise_std"])
    if noise > 0:
        rng = np.random.default_rng([int(spec.data["render"]["seed"]), int(index)])
        Y_img = Y_img + noise * rng.standard_normal(Y_img.shape)
    return Y_img.astype(np.float32), ttc.astype(np.float32)


def _frame_rel(index):
    return f"frames/{index:04d}.exr"


def render_sequence(spec, out_dir, *, overwrite=False, progress=True, stream=sys.stderr, max_frames=None):
    """Render every frame of a sequence spec into ``out_dir`` (resumable; see module notes)."""
    import shutil

    from vtcsuite import __version__

    check_texture(spec.data["target"]["texture"])
    if spec.data["render"]["renderer"] != "reference":
        raise ValueError("render.renderer = 'mitsuba' is not available for sequences yet; use 'reference'")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {str(out)!r} exists and is not a folder")
    manifest = read_manifest(out) if out.is_dir() else None
    if manifest is not None and manifest.get("spec_digest") != spec.digest:
        if not overwrite:
            raise DatasetError(f"{out} holds a dataset made from a different spec; use another --out, or --overwrite")
        shutil.rmtree(out / "frames", ignore_errors=True)
        (out / "manifest.json").unlink()
        manifest = None
    if manifest is None:
        if out.is_dir() and any(out.iterdir()) and not overwrite:
            raise DatasetError(f"{out} is not empty and holds no dataset; refusing to write into it")
        from .dataset import FORMAT

        manifest = {"format": FORMAT, "kind": "sequence", "sequence_format": SEQUENCE_FORMAT, "spec": spec.data,
                    "spec_digest": spec.digest, "spec_source": spec.source, "frames": []}
        write_json_atomic(out / "manifest.json", manifest)
    entries = {e["attributes"]["frame_index"]: e for e in manifest["frames"]}
    tex = load_texture(spec.data["target"]["texture"])
    poses, truth = spec.poses(), spec.ground_truth()
    K = spec.intrinsics
    n = spec.data["motion"]["frames"]
    done = 0
    t0 = time.perf_counter()
    for k in range(n):
        rel = _frame_rel(k)
        e = entries.get(k)
        if e is not None and (out / rel).is_file() and sha256_file(out / rel) == e["sha256"]:
            continue
        if max_frames is not None and done >= max_frames:
            break
        Y, ttc = render_sequence_frame(spec, k, texture=tex, pose=poses[k], truth=truth[k])
        g = truth[k]
        attrs = {"frame_index": k, "time_s": g["time_s"], "Z0_mm": g["Z0_mm"], "Z_X": g["Z_X"], "Z_Y": g["Z_Y"],
                 "U_mm_s": g["U_mm_s"], "V_mm_s": g["V_mm_s"], "W_mm_s": g["W_mm_s"], "A_rad_s": g["A_rad_s"],
                 "B_rad_s": g["B_rad_s"], "C_rad_s": g["C_rad_s"], "ttc_centre_s": float(g["ttc_centre_s"]),
                 "fx_px": K.fx, "fy_px": K.fy, "xc_px": K.xc, "yc_px": K.yc, "texture": spec.data["target"]["texture"],
                 "texel_mm": float(spec.data["target"]["texel_mm"]), "renderer": f"reference {__version__} sequence",
                 "supersample": int(spec.data["render"]["supersample"]), "noise_std": float(spec.data["render"]["noise_std"]),
                 "seed": int(spec.data["render"]["seed"]), "spec_digest": spec.digest,
                 "plane_origin_mm": ",".join(f"{v:.9g}" for v in g["plane_origin_mm"]),
                 "plane_axes": ",".join(f"{v:.9g}" for row in g["plane_axes"] for v in row)}
        write_exr(out / rel, Y, attrs, extra_channels={"ttc_true_s": ttc})
        entries[k] = {"path": rel, "sha256": sha256_file(out / rel), "attributes": attrs}
        manifest["frames"] = [entries[i] for i in sorted(entries)]
        write_json_atomic(out / "manifest.json", manifest)
        done += 1
        if progress and (stream.isatty() or k + 1 == n or (k + 1) % max(1, n // 4) == 0):
            fps = done / (time.perf_counter() - t0)
            stream.write(f"{chr(13) if stream.isatty() else ''}sequence {spec.name}: {k + 1}/{n} frames, {fps:.1f} fps"
                         f"{'' if stream.isatty() else chr(10)}")
            stream.flush()
    if progress and stream.isatty():
        stream.write("\n")
    return {"out": str(out), "rendered": done, "total": n}


def open_sequence(root):
    """``(spec, frames)``: the sequence spec and, per frame, ``(Y, ttc_true_s, attributes)`` loaders."""
    from vtcsuite.scenes.sequence import parse_sequence_spec

    m = read_manifest(root)
    if m is None or m.get("kind") != "sequence":
        raise DatasetError(f"{root}: not a sequence dataset")
    spec = parse_sequence_spec(m["spec"], source=str(Path(root) / "manifest.json"))
    frames = [(Path(root) / e["path"], e["attributes"]) for e in sorted(m["frames"], key=lambda e: e["attributes"]["frame_index"])]
    return spec, frames, m


def verify_sequence(root):
    spec, frames, m = open_sequence(root)
    have = {a["frame_index"]: (p, e) for (p, a), e in zip(frames, sorted(m["frames"], key=lambda e: e["attributes"]["frame_index"]))}
    missing, corrupt = [], []
    for k in range(spec.data["motion"]["frames"]):
        if k not in have or not have[k][0].is_file():
            missing.append(_frame_rel(k))
        elif sha256_file(have[k][0]) != have[k][1]["sha256"]:
            corrupt.append(_frame_rel(k))
        else:
            try:
                read_exr(have[k][0], channels=("Y", "ttc_true_s"))
            except DatasetError:
                corrupt.append(_frame_rel(k))
    return missing, corrupt

"""The texture library: natural photographs and deterministic procedural families.

Every texture has a *source image*: a single-channel float32 array with values in (0, 1] (linear
radiance before the spec's ``radiance`` scale; :func:`load_texture_image`), and its colour form
(:func:`load_texture_rgb`: the file's RGB, or the grey image repeated). Procedural textures are
periodic by construction and reproducible from their seed; photographs and image files are not.

Tiling (:data:`TILINGS`, the spec's ``target.tiling``) says how a source image covers the plane:
``"repeat"`` (the image itself repeats: the default of procedural textures), ``"mirror"`` (the
2H x 2W tile of the image and its flips repeats, seamless for any image: the default of
photographs and files) or ``"none"`` (the image once; its edge texels continue beyond it, which the
spec refuses to show). Whatever the tiling, the centre of the *source image* is at the view centre
(plus the spec's ``target.offset_mm``): :func:`texture_layout` gives the tile the renderers repeat
and where that centre lies in it. :func:`load_texture` is the periodic tile of a texture's default
tiling (what sequences repeat).

Texel size. The tile is laid on the plane with a physical texel size ``texel_mm`` chosen by the
renderer (:func:`texel_size_mm`): at most half the footprint of one pixel at the nearest distance
of the trajectory, so that no texture shows its own band limit as blur. The photographs have only
512 texels; at that texel size they repeat every 1024 texels (mirrored), which the library
records (``period_texels``) and the report states. Where a spec forces a coarser ``texel_mm``,
:func:`texel_size_mm` reports the texture as too coarse.

Spectral slope. ``beta`` is the measured slope of the radially averaged amplitude spectrum,
``|F(f)| ~ f^-beta``, fitted by least squares in log-log over 4/N .. 1/4 cycles/texel
(:func:`spectral_slope`). It matters: the physics notes predict
``(dIQM/dt)/IQM ~= (2 - beta) VTC + (beta - 1) Rdot / R``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, Dict, Mapping, NamedTuple, Tuple

import numpy as np

from vtcsuite.fileio import read_exr_file, sha256_file, write_cache_file
from vtcsuite.imaging import luminance

__all__ = ["LIBRARY_VERSION", "TEXTURES", "TILINGS", "TextureDef", "TextureLayout", "check_texture",
           "default_tiling", "texture_is_colour", "load_texture", "load_texture_image", "load_texture_rgb", "spectral_slope",
           "texel_size_mm", "texture_info", "texture_key", "texture_layout", "texture_sha256",
           "texture_size_texels", "tile_geometry", "tile_source_index", "TileGeometry", "texture_files",
           "register_texture_files", "resolved_texture_path", "file_sha256", "texture_cache_dir", "is_file_texture"]

PROCEDURAL_SIZE = 2048  # texels per side of a procedural tile

#: How a source image covers the plane (``target.tiling``), see the module docstring.
TILINGS = ("mirror", "repeat", "none")

#: Version of the library's generators: raise it whenever a library tile's content changes, so that
#: every spec digest (which covers :func:`texture_sha256`) changes with it.
LIBRARY_VERSION = 1


def _normalise(z: np.ndarray, mean=0.5, std=0.12) -> np.ndarray:
    z = (z - z.mean()) / z.std()
    return np.clip(mean + std * z, 1e-3, 1.0).astype(np.float32)


def _freq(n):
    f = np.fft.fftfreq(n)
    return np.meshgrid(f, f, indexing="xy")  # FX varies along columns, FY along rows


def power_law_noise(beta: float, *, seed: int, n: int = PROCEDURAL_SIZE, anisotropy: float = 1.0,
                    angle_deg: float = 0.0) -> np.ndarray:
    """Periodic Gaussian noise with amplitude spectrum ``|F| ~ f^-beta`` (f in cycles/texel).

    ``anisotropy > 1`` stretches the spectrum along ``angle_deg`` (oriented, streaky noise:
    features elongated perpendicular to that direction).
    """
    rng = np.random.default_rng(seed)
    FX, FY = _freq(n)
    a = np.radians(angle_deg)
    fu = FX * np.cos(a) + FY * np.sin(a)
    fv = -FX * np.sin(a) + FY * np.cos(a)
    f = np.hypot(fu / anisotropy, fv)
    f[0, 0] = np.inf  # no DC
    spec = np.fft.fft2(rng.standard_normal((n, n))) * f**-beta
    return _normalise(np.real(np.fft.ifft2(spec)))


def pebbles(*, seed: int, n: int = PROCEDURAL_SIZE, n_cells: int = 900) -> np.ndarray:
    """Cellular (Worley) pebble texture: rounded cells of random grey with dark gaps."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    pts = rng.random((n_cells, 2)) * n
    tree = cKDTree(pts, boxsize=n)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64) + 0.5
    d, idx = tree.query(np.column_stack([xx.ravel() % n, yy.ravel() % n]), k=2)
    f1, f2 = d[:, 0], d[:, 1]
    edge = np.clip((f2 - f1) / 6.0, 0, 1)  # 0 at cell borders, 1 inside
    shade = rng.uniform(0.35, 0.9, n_cells)[idx[:, 0]]
    dome = 1 - 0.35 * (f1 / (f1 + f2)) ** 2  # gentle rounding towards the cell centre
    img = shade * dome * (0.15 + 0.85 * np.sqrt(edge))
    img = img.reshape(n, n)
    grain = power_law_noise(1.0, seed=seed + 1, n=n) - 0.5
    return np.clip(img + 0.1 * grain, 1e-3, 1.0).astype(np.float32)


def weave(*, seed: int, n: int = PROCEDURAL_SIZE, period: int = 32) -> np.ndarray:
    """Periodic basket weave: alternating over/under threads with a little fibre noise."""
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    half = period // 2
    thread_x = 0.5 + 0.5 * np.cos(2 * np.pi * yy / half)  # horizontal threads, across rows
    thread_y = 0.5 + 0.5 * np.cos(2 * np.pi * xx / half)
    over = ((xx // half + yy // half) % 2).astype(bool)
    img = np.where(over, 0.25 + 0.6 * thread_x, 0.25 + 0.6 * thread_y)
    fibre = power_law_noise(0.8, seed=seed, n=n) - 0.5
    return np.clip(img + 0.15 * fibre, 1e-3, 1.0).astype(np.float32)


def checker(*, seed: int = 0, n: int = PROCEDURAL_SIZE, period: int = 64) -> np.ndarray:
    """Checkerboard of 0.2 / 0.8 squares, ``period`` texels per pair of squares (seed unused)."""
    yy, xx = np.mgrid[0:n, 0:n]
    return np.where(((xx // (period // 2)) + (yy // (period // 2))) % 2 == 0, 0.8, 0.2).astype(np.float32)


def _photo(name: str) -> np.ndarray:
    """The N x N photograph itself (its mirrored tile is built by :func:`texture_layout`)."""
    import skimage.data

    img = getattr(skimage.data, name)().astype(np.float64)
    img = img / 255.0
    img = np.clip(img, 1e-3, 1.0)
    return img.astype(np.float32)


def _mirror_tile(img: np.ndarray) -> np.ndarray:
    """The 2H x 2W periodic tile of ``img`` and its flips (seamless: every edge meets its mirror)."""
    return np.block([[img, img[:, ::-1]], [img[::-1, :], img[::-1, ::-1]]])


@dataclass(frozen=True)
class TextureDef:
    name: str
    kind: str  # "photograph" or "procedural"
    family: str
    source: str
    make: Callable[[], np.ndarray]
    seed: int | None = None
    period_texels: int | None = None  # repeat period of the content within the tile, if shorter
    size_texels: int = PROCEDURAL_SIZE  # side of the square source image (known without generating it)


def _lib() -> Dict[str, TextureDef]:
    lib = {}

    def add(t: TextureDef):
        lib[t.name] = t

    for name in ("brick", "grass", "gravel"):
        add(TextureDef(name, "photograph", "natural", f"scikit-image skimage.data.{name}() (512x512, 8 bit), "
                       "mirrored into a periodic 1024x1024 tile", (lambda n=name: _photo(n)), None, 1024, 512))
    for i, beta in enumerate((0.5, 0.75, 1.0, 1.25, 1.5)):
        seed = 100 + i
        add(TextureDef(f"noise_b{int(round(beta * 100)):03d}", "procedural", "1/f^beta noise",
                       f"Gaussian noise, amplitude spectrum f^-{beta}, {PROCEDURAL_SIZE}^2, seed {seed}",
                       (lambda b=beta, s=seed: power_law_noise(b, seed=s)), seed))
    add(TextureDef("oriented_b100", "procedural", "anisotropic noise",
                   f"1/f noise stretched 4x in frequency along 30 deg, {PROCEDURAL_SIZE}^2, seed 200",
                   lambda: power_law_noise(1.0, seed=200, anisotropy=4.0, angle_deg=30.0), 200))
    add(TextureDef("pebbles", "procedural", "cellular", f"Worley cells (900), grey shading, 1/f grain, "
                   f"{PROCEDURAL_SIZE}^2, seed 300", lambda: pebbles(seed=300), 300))
    add(TextureDef("weave", "procedural", "periodic", "basket weave, period 32 texels, fibre noise, seed 400",
                   lambda: weave(seed=400), 400, 32))
    add(TextureDef("checker", "procedural", "periodic", "checkerboard 0.2/0.8, period 64 texels",
                   lambda: checker(), 0, 64))
    return lib


#: Name -> :class:`TextureDef` of every built-in texture (12).
TEXTURES: Dict[str, TextureDef] = _lib()


@lru_cache(maxsize=16)
def _builtin(name: str) -> np.ndarray:
    """The source image of a library texture (read-only): procedural ones from the per-machine cache
    (:func:`_cached_procedural`), generated once per machine instead of once per process."""
    d = TEXTURES[name]
    tex = _cached_procedural(name) if d.kind == "procedural" else d.make()
    tex.setflags(write=False)
    return tex


# -- the per-machine cache of generated library textures ------------------------------------------------
#: Environment variable naming the cache folder (an empty value turns the cache off).
CACHE_ENV = "VTCSUITE_CACHE_DIR"


def texture_cache_dir() -> Path | None:
    """Where generated library textures are cached: ``$VTCSUITE_CACHE_DIR/textures`` when set (empty: no
    cache), else ``$XDG_CACHE_HOME/vtcsuite/textures`` or ``~/.cache/vtcsuite/textures``."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return Path(env) / "textures" if env.strip() else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vtcsuite" / "textures"


def _procedural_cache_key(name: str) -> str:
    """What a cached tile must match: the texture's definition digest (:func:`texture_sha256`: name,
    source text, seed, period, size and :data:`LIBRARY_VERSION`) and the numerical libraries that
    generate it (numpy's RNG and FFT, scipy's k-d tree), so that an upgrade never serves a stale tile."""
    import scipy

    key = {"definition": texture_sha256(name), "library_version": LIBRARY_VERSION, "numpy": np.__version__,
           "scipy": scipy.__version__, "size": TEXTURES[name].size_texels, "dtype": "float32"}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _read_cached_tile(path: Path, side: int) -> np.ndarray | None:
    """The tile cached at ``path`` if its bytes hash to the SHA-256 recorded beside it and it is the
    float32 ``side x side`` array in (0, 1] a library tile is; else None (ignored, never trusted)."""
    try:
        want = path.with_suffix(".sha256").read_text().strip()
        data = path.read_bytes()
    except OSError:
        return None
    if hashlib.sha256(data).hexdigest() != want:
        return None
    try:
        import io

        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception:  # noqa: BLE001 - a damaged file whose digest file was rewritten with it
        return None
    if arr.dtype != np.float32 or arr.shape != (side, side) or not np.all(np.isfinite(arr)) \
            or arr.min() <= 0 or arr.max() > 1:
        return None
    return np.ascontiguousarray(arr)


def _write_cached_tile(path: Path, arr: np.ndarray) -> None:
    """Write ``arr`` as .npy and its SHA-256 beside it, each through a unique temporary renamed into place
    (concurrent writers of the same entry write the same bytes); a cache that cannot be written is skipped."""
    import io

    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    data = buf.getvalue()
    if write_cache_file(path, data):
        write_cache_file(path.with_suffix(".sha256"), hashlib.sha256(data).hexdigest().encode())


def cached_tile_path(name: str) -> Path | None:
    """The cache file of procedural library texture ``name`` (None when the cache is off)."""
    root = texture_cache_dir()
    return None if root is None else root / f"{name}-{_procedural_cache_key(name)[:32]}.npy"


def _cached_procedural(name: str) -> np.ndarray:
    """A procedural library tile from the cache, or generated (and cached) when the entry is absent,
    corrupt or of another definition or library version."""
    path = cached_tile_path(name)
    if path is not None:
        arr = _read_cached_tile(path, TEXTURES[name].size_texels)
        if arr is not None:
            return arr
    arr = TEXTURES[name].make()
    if path is not None:
        _write_cached_tile(path, arr)
    return arr


def default_tiling(name_or_path: str) -> str:
    """``"repeat"`` for procedural library textures (periodic by construction), ``"mirror"`` for the
    library's photographs and for image files."""
    d = TEXTURES.get(name_or_path)
    return "repeat" if d is not None and d.kind == "procedural" else "mirror"


def load_texture_image(name_or_path: str) -> np.ndarray:
    """The source image of a texture: read-only float32 ``(H, W)`` luminance with values in (0, 1].

    ``name_or_path`` is a library name (:data:`TEXTURES`) or a path to an image file (PNG, JPEG,
    TIFF, EXR read through scikit-image / OpenEXR; RGB is converted to Rec. 709 luminance,
    8- and 16-bit values are scaled to [0, 1], no transfer curve is undone). Raises
    ``FileNotFoundError`` naming the path when it does not exist and is no library name,
    ``ValueError`` naming it when it cannot be decoded as an image.
    """
    if name_or_path in TEXTURES:
        return _builtin(name_or_path)
    path = _file_path(name_or_path)
    return _file_image(path, _sha256_of(path)).lum


def load_texture_rgb(name_or_path: str) -> np.ndarray:
    """The source image in colour: read-only float32 ``(H, W, 3)``, linear (8/16-bit values scaled
    to [0, 1], each channel clipped below at 1e-3). Library textures and grey files: the grey image
    in all three channels. Its Rec. 709 luminance is :func:`load_texture_image` (before that one's
    clip at 1e-3)."""
    if name_or_path in TEXTURES:
        rgb = np.repeat(_builtin(name_or_path)[..., None], 3, axis=2)
        rgb.setflags(write=False)
        return rgb
    path = _file_path(name_or_path)
    decoded = _file_image(path, _sha256_of(path))
    lum, rgb = decoded.lum, decoded.rgb()
    if rgb is None:  # a grey file: its grey image in three channels, built when asked (not cached)
        rgb = np.repeat(lum[..., None], 3, axis=2)
        rgb.setflags(write=False)
    return rgb


_IS_COLOUR: Dict[str, bool] = {}


def texture_is_colour(name_or_path: str) -> bool:
    """Whether a texture's colour form has channels that differ somewhere (library textures are grey). Known
    once per file content and extension (a set drawing from many photographs decoded each again per scene:
    the decoded images' cache holds 8)."""
    if name_or_path in TEXTURES:
        return False
    path = _file_path(name_or_path)
    key = f"{_sha256_of(path)}{Path(path).suffix.lower()}"
    with _RESOLVE_LOCK:
        hit = _IS_COLOUR.get(key)
    if hit is not None:
        return hit
    if _file_image(path, _sha256_of(path)).grey:
        out = False
    else:
        rgb = load_texture_rgb(name_or_path)
        out = bool(np.any(rgb[..., 0] != rgb[..., 1]) or np.any(rgb[..., 0] != rgb[..., 2]))
    with _RESOLVE_LOCK:
        _IS_COLOUR[key] = out
    return out


def load_texture(name_or_path: str) -> np.ndarray:
    """A texture's periodic tile in its default tiling (:func:`default_tiling`): read-only float32
    ``(rows, cols)`` luminance in (0, 1].

    Procedural textures: the source image itself; photographs and files: their mirrored 2H x 2W
    tile (so that a plane of any size is covered without seams). The defocus renderers take the
    source image (:func:`load_texture_image`) and the spec's tiling instead; errors as there.
    """
    img = load_texture_image(name_or_path)
    if default_tiling(name_or_path) == "repeat":
        return img
    return _cached_mirror(name_or_path, texture_sha256(name_or_path) if name_or_path not in TEXTURES else "")


@lru_cache(maxsize=8)
def _cached_mirror(name_or_path: str, sha256: str) -> np.ndarray:
    tile = _mirror_tile(load_texture_image(name_or_path))
    tile.setflags(write=False)
    return tile


class TextureLayout(NamedTuple):
    """How a source image is laid on the plane: ``tile`` repeats with wrap mode ``wrap``
    (``"repeat"``, or ``"clamp"``: edge texels continue), and the source image's centre lies at
    ``centre_texel = (row, col)`` of the tile, in continuous texel coordinates (texel ``(i, j)``
    has its centre at ``(i + 0.5, j + 0.5)``)."""

    tile: np.ndarray
    centre_texel: Tuple[float, float]
    wrap: str


def texture_layout(image: np.ndarray, tiling: str) -> TextureLayout:
    """The :class:`TextureLayout` of source ``image`` under ``tiling`` (one of :data:`TILINGS`).

    ``"repeat"`` and ``"none"``: the image is the tile (``"none"`` clamps at its edges); ``"mirror"``:
    the 2H x 2W tile of the image and its flips, the original in the top-left quadrant. In every
    case the centre is the source image's, ``(H / 2, W / 2)``: the view centre sees the centre of
    the image, never a mirror junction. ``ValueError`` naming the value for another tiling or an
    image that is not 2-D.
    """
    img = np.asarray(image)
    geo = tile_geometry(img.shape, tiling)
    tile = _mirror_tile(img) if tiling == "mirror" else img
    return TextureLayout(tile, geo.centre_texel, geo.wrap)


class TileGeometry(NamedTuple):
    """The shape of :func:`texture_layout`'s tile, ``(rows, cols)``, its ``centre_texel`` and
    ``wrap``, known from the source image's shape alone (nothing is built)."""

    shape: Tuple[int, int]
    centre_texel: Tuple[float, float]
    wrap: str


def tile_geometry(image_shape, tiling: str) -> TileGeometry:
    """:class:`TileGeometry` of a source image of shape ``image_shape`` (rows, cols) under ``tiling``:
    what ``texture_layout(image, tiling)`` gives without building the tile (``"mirror"``: 2H x 2W).
    ``ValueError`` naming the value for another tiling or a shape that is not 2-D."""
    shape = tuple(int(n) for n in image_shape)
    if tiling not in TILINGS:
        raise ValueError(f"tiling must be one of {', '.join(TILINGS)}, got {tiling!r}")
    if len(shape) != 2:
        raise ValueError(f"a texture image must be 2-D (rows, cols), got shape {shape}")
    n_rows, n_cols = shape
    k = 2 if tiling == "mirror" else 1
    return TileGeometry((k * n_rows, k * n_cols), (0.5 * n_rows, 0.5 * n_cols),
                        "clamp" if tiling == "none" else "repeat")


def tile_source_index(tile_index, n_source: int, tiling: str) -> np.ndarray:
    """Source-image index of each index into :func:`texture_layout`'s tile along one axis.

    ``tile_index``: integer indices in ``[0, tile length)`` along an axis on which the source image
    has ``n_source`` texels (tile length ``n_source``, or ``2 n_source`` for ``"mirror"``). So
    ``texture_layout(img, tiling).tile[i, j] == img[tile_source_index(i, H, tiling),
    tile_source_index(j, W, tiling)]``: the identity for ``"repeat"`` and ``"none"``; for
    ``"mirror"`` the reflection ``t -> 2 n_source - 1 - t`` of the second half. ``ValueError``
    naming the value for another tiling or an index outside the tile.
    """
    t = np.asarray(tile_index, dtype=np.int64)
    n = int(n_source)
    if tiling not in TILINGS:
        raise ValueError(f"tiling must be one of {', '.join(TILINGS)}, got {tiling!r}")
    n_tile = 2 * n if tiling == "mirror" else n
    if t.size and (t.min() < 0 or t.max() >= n_tile):
        raise ValueError(f"tile indices must lie in [0, {n_tile}) for {n_source} source texels with tiling "
                         f"{tiling!r}, got [{t.min()}, {t.max()}]")
    return np.where(t < n, t, 2 * n - 1 - t) if tiling == "mirror" else t


def check_texture(name_or_path: str) -> None:
    """Raise unless ``name_or_path`` is a library name or an image file that decodes.

    ``FileNotFoundError`` (naming it) for neither a library name nor a file; ``ValueError`` naming
    the file and the decoder's complaint for a file that is no usable image (a text file, a
    truncated PNG, an image under 8 x 8 px). Decoded tiles are cached per file content; a library
    name is only looked up (its tile is generated when first rendered).
    """
    if name_or_path not in TEXTURES:
        load_texture_image(name_or_path)


def is_file_texture(name_or_path: str) -> bool:
    """Whether a spec's texture value names an image file (anything that is no library name)."""
    return name_or_path not in TEXTURES


# -- where a file texture's bytes are read from -----------------------------------------------------------
# A texture is named, everywhere, by its value in the spec (the path as recorded). Where its bytes are read
# from can be redirected: to the copy a dataset stores (vtcsuite.scenes.texture_store), so that a dataset's recorded
# spec resolves without its source file. Scoped mappings (``texture_files``: a bound spec's own look-ups) come
# first, innermost first; then the path itself; then, only where the path names no file, the process's
# registrations (``register_texture_files``: a dataset opened here, the last registration of a name winning),
# so that a source file that exists is never shadowed by a copy another dataset stored of its older content.
_SCOPED: list = []
_REGISTERED: Dict[str, str] = {}
_RESOLVE_LOCK = threading.RLock()


@contextmanager
def texture_files(mapping: Mapping[str, str] | None):
    """Within the block, file texture ``name`` reads its bytes from ``mapping[name]`` (a dataset's stored
    copy); names not in ``mapping`` resolve as before. Process-wide (threads see it too); nests."""
    m = {str(k): str(v) for k, v in (mapping or {}).items()}
    with _RESOLVE_LOCK:
        _SCOPED.append(m)
    try:
        yield m
    finally:
        with _RESOLVE_LOCK:
            for i in range(len(_SCOPED) - 1, -1, -1):
                if _SCOPED[i] is m:
                    del _SCOPED[i]
                    break


def register_texture_files(mapping: Mapping[str, str]) -> None:
    """From now on in this process, file texture ``name`` reads its bytes from ``mapping[name]`` unless a
    :func:`texture_files` block says otherwise (a dataset opened for reading: its textures resolve to its
    stored copies for whatever reads them later, a report's spectral section included)."""
    with _RESOLVE_LOCK:
        _REGISTERED.update({str(k): str(v) for k, v in mapping.items()})


def file_sha256(path) -> str:
    """SHA-256 of the bytes of the file at ``path`` (no texture look-up), once per file state."""
    return _sha256_of(str(Path(path).resolve()))


def resolved_texture_path(name_or_path: str) -> str:
    """The file a file texture's bytes are read from (see :func:`texture_files`); ``FileNotFoundError``
    naming the texture and where it looked if there is none."""
    return _file_path(name_or_path)


def _file_path(name_or_path: str) -> str:
    """The resolved path of a texture file; ``FileNotFoundError`` naming it if there is none."""
    with _RESOLVE_LOCK:
        mapped = next((m[name_or_path] for m in reversed(_SCOPED) if name_or_path in m), None)
        if mapped is None and not Path(name_or_path).is_file():
            mapped = _REGISTERED.get(name_or_path)  # only where the path itself names no file
    if mapped is not None:
        if not Path(mapped).is_file():
            raise FileNotFoundError(f"texture {name_or_path!r}: its stored copy {mapped!r} is missing")
        return str(Path(mapped).resolve())
    path = Path(name_or_path)
    if not path.is_file():
        where = "" if path.is_absolute() else f" (looked in {os.path.abspath(name_or_path)!r})"
        raise FileNotFoundError(
            f"texture {name_or_path!r} is neither a library texture ({', '.join(sorted(TEXTURES))}) nor an existing "
            f"file{where}"
        )
    return str(path.resolve())


_SHA_CACHE: "OrderedDict[tuple, str]" = OrderedDict()


def _sha256_of(path: str) -> str:
    """SHA-256 of a file's bytes, computed once per file state (path, device, inode, size, modification
    and change times in ns): a rewritten file gets a new digest, an unchanged one is not read again (a
    4096^2 16-bit PNG: about 0.1 s a read, which every look-up of the texture paid)."""
    st = os.stat(path)
    key = (path, st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    with _RESOLVE_LOCK:
        hit = _SHA_CACHE.get(key)
    if hit is not None:
        return hit
    digest = sha256_file(path)
    with _RESOLVE_LOCK:
        _SHA_CACHE[key] = digest
        while len(_SHA_CACHE) > 256:
            _SHA_CACHE.popitem(last=False)
    return digest


def texture_sha256(name_or_path: str) -> str:
    """SHA-256 identifying a texture's content, for the spec digest.

    A file texture: the SHA-256 of the image file's bytes (so editing the file changes every digest
    of a spec that uses it). A library texture: the SHA-256 of its definition (name, kind, family,
    source text, seed, period, tile size) and :data:`LIBRARY_VERSION`; hashing the generated tile
    itself would cost seconds per spec load for the 2048^2 procedural tiles.
    """
    if name_or_path in TEXTURES:
        d = TEXTURES[name_or_path]
        definition = {"library_version": LIBRARY_VERSION, "name": d.name, "kind": d.kind, "family": d.family,
                      "source": d.source, "seed": d.seed, "period_texels": d.period_texels,
                      "procedural_size": PROCEDURAL_SIZE}
        return hashlib.sha256(json.dumps(definition, sort_keys=True).encode()).hexdigest()
    return _sha256_of(_file_path(name_or_path))


def texture_key(name_or_path: str) -> str:
    """A folder name unique per texture identity: the library name for a library texture; for a
    file, its stem (made filename-safe) plus 8 hex digits of the SHA-256 of its normalised path
    (``grass`` and ``/any/dir/grass.png`` -> ``grass`` and ``grass-1a2b3c4d``; ``a/tex.png`` and
    ``b/tex.png`` differ). The path is normalised as written (``os.path.normpath``), not resolved
    against the working directory, so that a dataset verifies from any directory."""
    if name_or_path in TEXTURES:
        return name_or_path
    stem = "".join(c if (c.isalnum() or c in "-_") else "_" for c in Path(name_or_path).stem)
    h = hashlib.sha256(os.path.normpath(name_or_path).encode()).hexdigest()[:8]
    return f"{stem}-{h}"


_DECODED: "OrderedDict[str, tuple]" = OrderedDict()
_DECODED_MAX = 8


def _file_image(path: str, sha256: str) -> _Decoded:
    """``(luminance, rgb)`` of an image file, decoded once per content: keyed by ``sha256`` of its bytes
    (and the extension, which picks the decoder), not by path, so that a source file and a dataset's
    stored copy of it are decoded once."""
    key = f"{sha256}{Path(path).suffix.lower()}"
    with _RESOLVE_LOCK:
        hit = _DECODED.get(key)
        if hit is not None:
            _DECODED.move_to_end(key)
            return hit
    out = _decode_file_image(path)
    with _RESOLVE_LOCK:
        _DECODED[key] = out
        while len(_DECODED) > _DECODED_MAX:
            _DECODED.popitem(last=False)
    return out


class _Decoded:
    """A decoded image file: its float32 luminance (built at decode time) and its colour form, built on the
    first :func:`load_texture_rgb` from the decoded values kept until then (a grey render of a colour file
    never pays for the float32 colour image: a 4096^2 RGB file, 0.2 GB and half a second)."""

    __slots__ = ("lum", "grey", "_raw", "_scale", "_rgb", "_lock")

    def __init__(self, lum, raw, scale):
        self.lum, self.grey, self._raw, self._scale, self._rgb = lum, raw is None, raw, scale, None
        self._lock = threading.Lock()

    def rgb(self) -> np.ndarray | None:
        if self.grey:
            return None
        with self._lock:
            if self._rgb is None:
                raw, rgb = self._raw, np.empty(self._raw.shape, np.float32)
                floor = np.float32(1e-3)
                for r0 in range(0, raw.shape[0], _DECODE_ROWS):
                    lin = raw[r0:r0 + _DECODE_ROWS].astype(np.float64)
                    lin /= self._scale
                    blk = rgb[r0:r0 + _DECODE_ROWS]
                    blk[...] = lin
                    np.maximum(blk, floor, out=blk)  # = float32(clip(lin, 1e-3)): rounding is monotone
                rgb.setflags(write=False)
                self._rgb, self._raw = rgb, None
            return self._rgb


def _read_png(path: str) -> np.ndarray:
    """A PNG's pixels at their stored depth: OpenCV keeps 16-bit colour (scikit-image's PIL route reads a
    16-bit RGB PNG as 8 bit; 8-bit and grey PNGs decode to the same integers either way), RGB(A) order."""
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:  # not a PNG OpenCV decodes: the general route names the problem
        import skimage.io

        return skimage.io.imread(path)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


def _decode_file_image(path: str) -> _Decoded:
    check_image_size(path)  # from the header, before any pixel is decoded
    try:
        if path.lower().endswith(".exr"):
            arrays, _ = read_exr_file(path)
            img = arrays["Y"] if "Y" in arrays else np.stack([arrays[c] for c in ("R", "G", "B")], axis=-1)
        elif path.lower().endswith(".png"):
            img = _read_png(path)
        else:
            import skimage.io

            img = skimage.io.imread(path)
    except Exception as exc:  # the decoders raise many types (OSError, ValueError, SyntaxError, KeyError...)
        raise ValueError(f"texture file {path!r} cannot be decoded as an image: {type(exc).__name__}: {exc}") from None
    img = np.asarray(img)
    if img.dtype == object or not (np.issubdtype(img.dtype, np.number) or img.dtype == bool):
        raise ValueError(f"texture file {path!r} cannot be decoded as an image: got values of type {img.dtype}")
    scale = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(img.dtype, 1.0)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)) or min(img.shape[:2]) < 8:
        raise ValueError(f"texture file {path!r} must be a 2-D or RGB image of at least 8x8 px, got {img.shape}")
    # in blocks of rows, each as before (float64 values, luminance, clip, float32): the same numbers, with
    # the decoded image, the float32 luminance and one block in memory. Integer images have no non-finite
    # values and their range is the integers' (division by the scale is monotone): checked once, not per block.
    grey = img.ndim == 2
    integer = np.issubdtype(img.dtype, np.integer) or img.dtype == bool
    lum = np.empty(img.shape[:2], np.float32)
    if integer:
        lo, hi = float(img.min()) / scale, float(img.max()) / scale
    else:
        lo, hi = math.inf, -math.inf
    for r0 in range(0, img.shape[0], _DECODE_ROWS):
        lin = img[r0:r0 + _DECODE_ROWS].astype(np.float64)
        lin /= scale
        if not integer:
            if not np.all(np.isfinite(lin)):
                raise ValueError(f"texture file {path!r} holds non-finite values (nan or inf)")
            lo, hi = min(lo, float(lin.min())), max(hi, float(lin.max()))
        y = luminance(lin)  # float64, a new array (or ``lin`` itself for a grey image)
        np.maximum(y, 1e-3, out=y)  # = np.clip(y, 1e-3, None) for finite values
        lum[r0:r0 + _DECODE_ROWS] = y
    _check_texture_values(path, lo, hi, lum)
    lum.setflags(write=False)
    if not grey:
        img = np.ascontiguousarray(img)
        img.setflags(write=False)
    return _Decoded(lum, None if grey else img, scale)


#: Rows of a decoded image converted at a time (bounds the float64 working copy).
_DECODE_ROWS = 256
#: The largest texture value accepted: the renderers take values as linear reflectance times radiance;
#: beyond this the float32 blur sums lose the texture's contrast (and 1e30 overflows them).
MAX_TEXTURE_VALUE = 1e4
#: The least contrast (standard deviation over mean of the luminance) a texture may have: below it
#: the IQM is zero at every distance and no cue can be measured.
MIN_TEXTURE_CONTRAST = 1e-3
#: Bytes a file texture costs per texel at the peak of a render (decoded 16-bit RGB, float32 luminance and
#: colour, the mirrored tile, the spectral estimate), rounded up from ``benchmarks/bench_texture_memory.py``
#: through ``vtcsuite render`` (16-bit RGB PNG: 53 B/texel at 4096^2 with the interpreter's 0.27 GB, 40 at
#: 8192^2, 38 at 11473^2): the largest texture accepted then peaks at about a fifth of the machine's memory.
TEXTURE_BYTES_PER_TEXEL = 48


def max_texture_texels() -> int:
    """The most texels a file texture may have on this machine: a quarter of its memory over
    :data:`TEXTURE_BYTES_PER_TEXEL` (a worker process holds a texture; two workers and the parent must
    fit), at most 2^28 (16384^2)."""
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        mem = 8 << 30
    return int(min(1 << 28, mem // 4 // TEXTURE_BYTES_PER_TEXEL))


def image_size(path: str) -> Tuple[int, int]:
    """``(width, height)`` of an image file from its header alone (no pixel decoded)."""
    if path.lower().endswith(".exr"):
        import OpenEXR

        with OpenEXR.File(path, header_only=True) as f:
            (x0, y0), (x1, y1) = f.header()["dataWindow"]
        return int(x1) - int(x0) + 1, int(y1) - int(y0) + 1
    from PIL import Image

    bomb = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # the header only: this module's bound, not Pillow's, decides
    try:
        with Image.open(path) as im:
            return im.size
    finally:
        Image.MAX_IMAGE_PIXELS = bomb


def check_image_size(path: str) -> None:
    """Refuse (``ValueError``: size and bound) an image whose header claims more texels than
    :func:`max_texture_texels`, before it is decoded. A header that cannot be read is left to the decoder."""
    try:
        w, h = image_size(path)
    except Exception:  # noqa: BLE001 - the decoder gives the one-line reason below
        return
    limit = max_texture_texels()
    if w * h > limit:
        raise ValueError(f"texture file {path!r} is {w} x {h} = {w * h} texels; the bound on this machine is {limit} "
                         f"texels (a quarter of its memory at {TEXTURE_BYTES_PER_TEXEL} bytes a texel): downscale it")


def _check_texture_values(path: str, lo: float, hi: float, lum: np.ndarray) -> None:
    if lo < 0:
        raise ValueError(f"texture file {path!r} holds negative values (min {lo:.4g}); a texture is a linear "
                         "reflectance or radiance, >= 0")
    if hi > MAX_TEXTURE_VALUE:
        raise ValueError(f"texture file {path!r} holds values up to {hi:.4g}, beyond the renderers' range "
                         f"(max {MAX_TEXTURE_VALUE:g}); scale it")
    if hi <= 1e-3:
        raise ValueError(f"texture file {path!r} is black (every value <= 0.001, max {hi:.3g}): no light reaches the "
                         "camera from it and no cue can be measured")


def texture_contrast(name_or_path: str) -> float:
    """Standard deviation over mean of a texture's source luminance (library textures: their tile)."""
    img = load_texture_image(name_or_path)
    mean = float(img.mean(dtype=np.float64))
    return float(img.std(dtype=np.float64)) / mean if mean > 0 else 0.0


def texture_contrast_warning(name_or_path: str) -> str | None:
    """One line when a texture has no contrast (std/mean below :data:`MIN_TEXTURE_CONTRAST`): its IQM is
    zero at every distance, so the cues are undefined (Monte Carlo noise is all a render of it shows:
    a control, not an experiment); ``None`` otherwise."""
    c = texture_contrast(name_or_path)
    if c >= MIN_TEXTURE_CONTRAST:
        return None
    return (f"texture {name_or_path!r} has no contrast (std/mean = {c:.2g} < {MIN_TEXTURE_CONTRAST:g}): its IQM is zero "
            "at every distance and no VTC or TVTC can be measured from it (only the renderer's noise)")


def spectral_slope(tex: np.ndarray, *, f_lo: float | None = None, f_hi: float = 0.25) -> float:
    """Slope ``beta`` of the radially averaged amplitude spectrum, ``|F| ~ f^-beta``.

    Least-squares line through log(mean |F| in a ring) against log(f), rings 1 cycle/tile wide,
    over ``f_lo`` (default 4 cycles per tile) to ``f_hi`` cycles/texel.
    """
    t = np.asarray(tex, dtype=np.float64)
    t = t - t.mean()
    n0, n1 = t.shape
    F = np.fft.fft2(t)
    del t
    F = np.abs(F)  # the complex spectrum is freed here: one float64 image and one complex image at most
    fy = np.fft.fftfreq(n0)[:, None]
    fx = np.fft.fftfreq(n1)[None, :]
    n = min(n0, n1)
    f_lo = 4.0 / n if f_lo is None else f_lo
    f = np.hypot(fx, fy)
    f *= n
    np.round(f, out=f)
    ring = f.astype(np.int32).ravel()
    del f
    sums = np.bincount(ring, F.ravel())
    del F
    counts = np.bincount(ring)
    k = np.arange(sums.size)
    fr = k / n
    sel = (fr >= f_lo) & (fr <= f_hi) & (counts > 0) & (sums > 1e-12 * sums.max())  # empty rings (periodic textures) out
    if sel.sum() < 2:  # a featureless (constant) texture has no spectrum to fit
        return float("nan")
    amp = sums[sel] / counts[sel]
    slope = np.polyfit(np.log(fr[sel]), np.log(amp), 1)[0]
    return float(-slope)


def _ring_sums_numpy(D: np.ndarray, fy: np.ndarray, fx: np.ndarray, n: int, size: int):
    """The ring sums and texel counts of :func:`spectral_slope_mirrored` by numpy (``np.bincount`` over the
    rounded radii): the second route of the compiled one (:func:`vtcsuite.scenes._ring_sums.ring_sums`),
    which sums the same weights in the same order. Several full-size temporaries: 1.1 s for a 4096^2
    image against 0.17 s."""
    H, W = D.shape
    f = np.hypot(fx[None, :], fy[:, None])
    f *= n
    np.round(f, out=f)
    ring = f.astype(np.intp)  # bincount's own index type: no converted copy per call
    del f
    m1 = np.where(np.arange(H) == 0, 1.0, 2.0)[:, None]  # k and 2N - k
    m2 = np.where(np.arange(W) == 0, 1.0, 2.0)[None, :]
    sums = np.bincount(ring.ravel(), (D * (m1 * m2)).ravel(), minlength=size)  # 1, 2 or 4: exact
    counts = (4 * np.bincount(ring[1:, 1:].ravel(), minlength=size) + 2 * np.bincount(ring[0, 1:], minlength=size)
              + 2 * np.bincount(ring[1:, 0], minlength=size) + np.bincount(ring[:1, 0], minlength=size))
    return sums, counts


def _compiled_ring_sums():
    from vtcsuite.scenes._ring_sums import ring_sums  # numba, imported where it is needed

    return ring_sums


def spectral_slope_mirrored(img: np.ndarray, *, f_hi: float = 0.25, numpy_route: bool = False) -> float:
    """:func:`spectral_slope` of the mirrored 2H x 2W tile of ``img`` (:func:`_mirror_tile`), without
    building it: the DFT of an even-symmetric extension has the magnitude of the DCT-II of the image
    (``|X[k]| = |DCT2[k]|`` for ``k < N``, ``X[N] = 0``, ``|X[2N - k]| = |X[k]|``, on each axis), so the
    ring sums over the full tile are the DCT's magnitudes weighted by their multiplicities. The same
    rings and frequencies as the direct estimate, summed in another order; a quarter of the texels
    transformed and no complex array (a 4096^2 image: 0.3 GB instead of 2.6 GB). The rings are summed by a
    compiled loop (0.17 s for a 4096^2 image); ``numpy_route=True`` sums them by ``np.bincount`` instead
    (1.1 s), the same numbers bit for bit (the tests' second route)."""
    from scipy.fft import dctn

    t = np.array(img, dtype=np.float64)  # a copy, transformed in place
    H, W = t.shape
    t -= t.mean()
    # unnormalised: the DFT's magnitude on the tile, k < N (the 1-D transforms split over two threads: the
    # same numbers, each transform computed alike)
    D = dctn(t, type=2, overwrite_x=True, workers=min(2, os.cpu_count() or 1))
    del t
    np.abs(D, out=D)
    D[0, 0] = 0.0  # the mean, removed
    n = min(2 * H, 2 * W)
    fy = np.fft.fftfreq(2 * H)[:H]  # k / (2H), k < H: the tile's frequencies of the DCT rows
    fx = np.fft.fftfreq(2 * W)[:W]
    size = int(np.round(np.hypot(fx[-1], fy[-1]) * n)) + 2 + n  # past the largest ring; room for row H, column W
    sums, counts = (_ring_sums_numpy if numpy_route else _compiled_ring_sums())(D, fy, fx, n, size)
    del D
    # the tile's row H (fy = -1/2) and column W (fx = -1/2) hold zeros: they count, with no amplitude
    row = np.round(np.hypot(np.fft.fftfreq(2 * W), 0.5) * n).astype(np.int64)  # all 2W columns of row H
    col = np.round(np.hypot(0.5, np.fft.fftfreq(2 * H)) * n).astype(np.int64)  # all 2H rows of column W
    counts += np.bincount(row, minlength=size)[:size] + np.bincount(col, minlength=size)[:size]
    counts[int(round(np.hypot(0.5, 0.5) * n))] -= 1  # (H, W) was counted in both
    f_lo = 4.0 / n
    k = np.arange(sums.size)
    fr = k / n
    sel = (fr >= f_lo) & (fr <= f_hi) & (counts > 0) & (sums > 1e-12 * sums.max())
    if sel.sum() < 2:
        return float("nan")
    amp = sums[sel] / counts[sel]
    return float(-np.polyfit(np.log(fr[sel]), np.log(amp), 1)[0])


#: File textures whose mirrored tile has more texels than this get their spectral slope from the DCT
#: (:func:`spectral_slope_mirrored`); smaller ones keep the direct FFT of the tile, so the recorded beta of
#: datasets made before is unchanged (the two agree to rounding, far below the 3 decimals recorded).
DIRECT_SLOPE_MAX_TILE_TEXELS = 2048 * 2048


def texture_info(name_or_path: str) -> dict:
    """What identifies and characterises a texture, library or file.

    ``name``, ``kind`` (``"photograph"``, ``"procedural"`` or ``"file"``), ``family`` (the
    library's, ``"file"`` for user images), ``source``, ``seed``, ``sha256``
    (:func:`texture_sha256`), ``size_texels = [width, height]`` of the source image,
    ``tile_texels = [rows, cols]`` and ``period_texels`` of its default periodic tile
    (:func:`load_texture`), and ``beta``, the measured spectral slope (:func:`spectral_slope`) of that
    tile (mirroring removes the edge discontinuities of a photograph, which would otherwise add a
    1/f cross to its spectrum), rounded to 3 decimals. Cached per content.
    """
    if name_or_path in TEXTURES:
        return dict(_library_info(name_or_path))
    path = _file_path(name_or_path)
    return dict(_file_info(name_or_path, _sha256_of(path), path))


@lru_cache(maxsize=64)
def _library_info(name: str) -> dict:
    d = TEXTURES[name]
    img, tile = _builtin(name), load_texture(name)
    return {
        "name": d.name,
        "kind": d.kind,
        "family": d.family,
        "source": d.source,
        "seed": d.seed,
        "sha256": texture_sha256(name),
        "size_texels": [int(img.shape[1]), int(img.shape[0])],
        "tile_texels": list(tile.shape),
        "period_texels": d.period_texels or tile.shape[0],
        "beta": round(spectral_slope(tile), 3),
    }


_INFO: "OrderedDict[tuple, dict]" = OrderedDict()


def _file_info(name: str, sha256: str, path: str) -> dict:
    """:func:`texture_info` of a file texture, once per name, content and extension (not per path: a
    stored copy of the source gives the same record without computing it again)."""
    key = (name, sha256, Path(path).suffix.lower())
    with _RESOLVE_LOCK:
        hit = _INFO.get(key)
    if hit is not None:
        return hit
    cached = _read_cached_record(sha256, key[2])
    if cached is not None:
        out = {**cached, "name": name, "source": name}
    else:
        out = _compute_file_info(path, name, sha256)
        _write_cached_record(sha256, key[2], out)
    with _RESOLVE_LOCK:
        _INFO[key] = out
        while len(_INFO) > 64:
            _INFO.popitem(last=False)
    return out


#: Version of what a file texture's record holds and how it is computed (decode, luminance, spectral slope):
#: raise it when any of these changes, so that no cached record of the old rule is served.
FILE_RECORD_VERSION = 1
_RECORD_FIELDS = ("kind", "family", "seed", "sha256", "size_texels", "tile_texels", "period_texels", "beta")


#: The distributions whose code a file texture's record depends on: the decoders (OpenCV for PNG, scikit-image
#: and its imageio / Pillow / tifffile back ends and tifffile's imagecodecs for the other formats, OpenEXR),
#: numpy (luminance, FFT), scipy (the large tiles' DCT) and numba (the mirrored tile's ring sums). An upgrade of
#: any of them is another cache key: a decoder that changed how it reads a file (16-bit colour, a colour profile)
#: must not be answered by a record of the old decode. OpenCV's own version is read from the module too (an
#: OpenCV installed by the system has no distribution metadata).
RECORD_DEPENDENCIES = ("opencv-python-headless", "opencv-python", "scikit-image", "imageio", "pillow", "tifffile",
                       "imagecodecs", "OpenEXR", "numpy", "scipy", "numba")


@lru_cache(maxsize=1)
def _record_dependency_versions() -> tuple:
    import importlib.metadata as md

    out = []
    for dist in RECORD_DEPENDENCIES:
        try:
            out.append((dist, md.version(dist)))
        except md.PackageNotFoundError:
            out.append((dist, None))
    try:
        import cv2

        out.append(("cv2", str(cv2.__version__)))
    except ImportError:  # pragma: no cover - OpenCV is a dependency
        out.append(("cv2", None))
    return tuple(out)


def _record_path(sha256: str, suffix: str) -> Path | None:
    root = texture_cache_dir()
    if root is None:
        return None
    key = hashlib.sha256(json.dumps({"sha256": sha256, "suffix": suffix, "version": FILE_RECORD_VERSION,
                                     "numpy": np.__version__, "libraries": _record_dependency_versions()},
                                    sort_keys=True).encode()).hexdigest()
    return root / "records" / f"{key[:40]}.json"


def _read_cached_record(sha256: str, suffix: str) -> dict | None:
    """The content fields of a file texture's record from the per-machine cache (its spectral slope and
    size without decoding the file: a 4096^2 PNG's record in milliseconds instead of seconds), or None when
    absent or not intact (a body that does not hash to its recorded digest, another file's record)."""
    path = _record_path(sha256, suffix)
    if path is None:
        return None
    try:
        doc = json.loads(path.read_text())
        body = doc["record"]
        ok = (doc["sha256"] == hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
              and body.get("sha256") == sha256 and set(body) == set(_RECORD_FIELDS))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return body if ok else None


def _write_cached_record(sha256: str, suffix: str, record: dict) -> None:
    path = _record_path(sha256, suffix)
    if path is None:
        return
    body = {k: record[k] for k in _RECORD_FIELDS}
    doc = {"record": body, "sha256": hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()}
    write_cache_file(path, json.dumps(doc, sort_keys=True).encode())


def _compute_file_info(path: str, name: str, sha256: str) -> dict:
    img = _file_image(path, sha256).lum
    tile_shape = (2 * img.shape[0], 2 * img.shape[1])
    if tile_shape[0] * tile_shape[1] <= DIRECT_SLOPE_MAX_TILE_TEXELS:
        beta = spectral_slope(_mirror_tile(img))
    else:
        beta = spectral_slope_mirrored(img)
    return {
        "name": name,
        "kind": "file",
        "family": "file",
        "source": name,
        "seed": None,
        "sha256": sha256,
        "size_texels": [int(img.shape[1]), int(img.shape[0])],
        "tile_texels": list(tile_shape),
        "period_texels": int(tile_shape[0]),
        "beta": round(beta, 3),
    }


def texture_size_texels(name_or_path: str) -> Tuple[int, int]:
    """``(width, height)`` of a texture's source image; library textures without generating them."""
    d = TEXTURES.get(name_or_path)
    if d is not None:
        return d.size_texels, d.size_texels
    h, w = load_texture_image(name_or_path).shape
    return int(w), int(h)


def texel_size_mm(nearest_mm: float, focal_length_px: float, *, requested_mm: float | None = None) -> dict:
    """Physical texel size for a trajectory whose nearest distance is ``nearest_mm``.

    The pixel footprint on a fronto-parallel plane at distance R is ``R / f_px`` mm. Default
    texel: half the footprint at the nearest distance. Returns ``texel_mm``, the footprint, the
    ratio texel/pixel at the nearest distance, and ``too_coarse`` (ratio > 0.5, only possible
    with a ``requested_mm``).
    """
    footprint = nearest_mm / focal_length_px
    texel = 0.5 * footprint if requested_mm is None else float(requested_mm)
    ratio = texel / footprint
    return {"texel_mm": texel, "pixel_footprint_nearest_mm": footprint, "texel_per_pixel_nearest": ratio,
            "too_coarse": bool(ratio > 0.5 + 1e-9)}

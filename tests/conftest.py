import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _texture_cache(tmp_path_factory):
    """The per-machine caches (scenes/textures.py: textures; datasets.py: verified stamps) of this test
    session: a folder under pytest's own temporary root (rotated, so nothing piles up in /tmp), shared by
    the session's processes (workers and subprocesses inherit the environment), never the user's
    ~/.cache/vtcsuite."""
    old = os.environ.get("VTCSUITE_CACHE_DIR")
    os.environ["VTCSUITE_CACHE_DIR"] = str(tmp_path_factory.mktemp("vtcsuite-cache"))
    yield
    if old is None:
        os.environ.pop("VTCSUITE_CACHE_DIR", None)
    else:
        os.environ["VTCSUITE_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def mitsuba_variant():
    """The Mitsuba variant chosen for this machine; skips if none renders."""
    try:
        from vtcsuite.render.mitsuba_renderer import choose_variant
        return choose_variant("auto")
    except Exception as exc:  # pragma: no cover
        pytest.skip(f"no working Mitsuba variant: {exc}")

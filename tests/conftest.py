import os
import tempfile

import pytest

# The per-machine texture cache (scenes/textures.py) of this test session: a temporary folder shared by
# the session's processes (workers inherit the environment), never the user's ~/.cache/vtcsuite.
os.environ["VTCSUITE_CACHE_DIR"] = tempfile.mkdtemp(prefix="vtcsuite-test-cache-")


@pytest.fixture(scope="session")
def mitsuba_variant():
    """The Mitsuba variant chosen for this machine; skips if none renders."""
    try:
        from vtcsuite.render.mitsuba_renderer import choose_variant
        return choose_variant("auto")
    except Exception as exc:  # pragma: no cover
        pytest.skip(f"no working Mitsuba variant: {exc}")

import pytest


@pytest.fixture(scope="session")
def mitsuba_variant():
    """The Mitsuba variant chosen for this machine; skips if none renders."""
    try:
        from vtcsuite.render.mitsuba_renderer import choose_variant
        return choose_variant("auto")
    except Exception as exc:  # pragma: no cover
        pytest.skip(f"no working Mitsuba variant: {exc}")

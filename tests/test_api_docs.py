"""The examples of docs/api.md run as written: every ```python block, in order, in one fresh interpreter
(an empty working folder), so that registrations made by an example stay in that process."""

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "api.md"


def _blocks(text: str) -> list:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_doc_has_examples_for_every_part():
    blocks = _blocks(DOC.read_text())
    text = "\n".join(blocks)
    assert len(blocks) >= 6
    for call in ("vs.load_spec(", "vs.predict(", "vs.render_dataset(", "vs.analyze(", "vs.register_measure(",
                 "vs.register_estimator(", "vs.make_baseline(", "assert_cue_metrics(", "vs.open_dataset(",
                 "vs.verify("):
        assert call in text, call


def test_api_doc_examples_run(tmp_path):
    script = tmp_path / "examples.py"
    script.write_text("\n\n".join(_blocks(DOC.read_text())))
    (tmp_path / "tests").mkdir()
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = r.stdout
    assert "grass:" in out and "metrics checked in" in out
    assert (tmp_path / "tests" / "example_baseline.json").is_file()


def test_public_names_resolve_and_nothing_else_is_exported():
    import vtcsuite

    for name in vtcsuite.__all__:
        assert getattr(vtcsuite, name) is not None, name
    from vtcsuite import api

    assert set(api.__all__) | {"__version__"} == set(vtcsuite.__all__)
    try:
        vtcsuite.not_a_name
    except AttributeError as exc:
        assert "not_a_name" in str(exc)
    else:  # pragma: no cover
        raise AssertionError("an unknown attribute must raise AttributeError")

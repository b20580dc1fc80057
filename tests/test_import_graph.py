"""tools/import_graph.py finds cycles, back edges, sideways edges and function-local imports, on a
small synthetic package tree whose answers are known by construction."""

import importlib.util
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "import_graph.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("import_graph", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def make_tree(root: Path):
    files = {
        "vtcsuite/__init__.py": '__version__ = "0"\n',
        "vtcsuite/cli.py": "from vtcsuite.render import a\nfrom vtcsuite.scenes.spec import load\n",
        "scenes/__init__.py": "",
        "scenes/spec.py": "def load():\n    from vtcsuite.analysis.cues import vtc  # back edge, hidden in a function\n",
        "analysis/__init__.py": "from .cues import vtc\n",
        "analysis/cues.py": "from vtcsuite.scenes import spec\n\ndef vtc():\n    pass\n",
        "analysis/x.py": "from vtcsuite.render.a import f  # sideways\n",
        "render/__init__.py": "",
        "render/a.py": "from . import b\n\ndef f():\n    pass\n",
        "render/b.py": "from .a import f\n",
    }
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


def test_findings_on_a_known_tree(tool, tmp_path):
    make_tree(tmp_path)
    g = tool.build_graph(tmp_path)
    assert set(g["modules"]) == {"vtcsuite", "vtcsuite.cli", "vtcsuite.scenes", "vtcsuite.scenes.spec",
                                 "vtcsuite.analysis", "vtcsuite.analysis.cues", "vtcsuite.analysis.x",
                                 "vtcsuite.render", "vtcsuite.render.a", "vtcsuite.render.b"}
    assert sorted(map(sorted, g["cycles"])) == [["vtcsuite.analysis.cues", "vtcsuite.scenes.spec"],
                                                ["vtcsuite.render.a", "vtcsuite.render.b"]]
    assert [(s, d, e["local"]) for s, d, e in g["back"]] == [("vtcsuite.scenes.spec", "vtcsuite.analysis.cues", True)]
    assert [(s, d) for s, d, _ in g["sideways"]] == [("vtcsuite.analysis.x", "vtcsuite.render.a")]
    # the package __init__ re-exporting its own module is an edge, not a cycle
    assert ("vtcsuite.analysis", "vtcsuite.analysis.cues") in g["edges"]
    assert not g["edges"][("vtcsuite.cli", "vtcsuite.render.a")]["local"]


def test_writes_markdown_and_png(tool, tmp_path):
    make_tree(tmp_path / "repo")
    out = tmp_path / "arch"
    assert tool.main(["--root", str(tmp_path / "repo"), "--out", str(out)]) == 0
    md = (out / "imports.md").read_text()
    assert "```mermaid\ngraph TD" in md and "m_vtcsuite_scenes_spec -.-> m_vtcsuite_analysis_cues" in md
    assert "| 3 | renderers, analysis | `render/` |" in md and "import cycles: 2" in md
    assert (out / "imports.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

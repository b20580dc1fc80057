"""The committed reports as users open them: every index.html embeds every image its Markdown source
references and shows no raw Markdown (tables, bold, image links)."""

import re
from pathlib import Path

import pytest

REPORTS = Path(__file__).resolve().parents[1] / "reports"
PAGES = sorted(REPORTS.rglob("index.html"))


def _source(page: Path) -> Path:
    for name in ("summary.md", "README.md"):
        if (page.parent / name).is_file():
            return page.parent / name
    raise AssertionError(f"{page} has no Markdown source beside it")


def test_every_report_folder_has_a_page():
    names = {p.parent.relative_to(REPORTS).as_posix() for p in PAGES}
    assert {"paper", "paper/ttc", "ttc", "theory", "renderer", "datasets"} <= names


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.parent.relative_to(REPORTS).as_posix())
def test_page_embeds_every_figure_and_has_no_raw_markdown(page):
    md = _source(page).read_text()
    html = page.read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert html.count('src="data:image/png;base64,') == len(images)
    for ref in images:
        assert (page.parent / ref).is_file(), ref
    text = re.sub(r"<[^>]+>", " ", re.sub(r'src="data:[^"]+"', "", html))
    assert "**" not in text and "![" not in text and "|---" not in text


#: The committed folders the suite's commands write (reports/architecture is drawn by tools/import_graph.py).
SUITE_FOLDERS = ["paper", "paper-full", "ttc", "theory", "renderer", "datasets", "navigation", "stereo"]


@pytest.mark.parametrize("name", SUITE_FOLDERS)
def test_committed_report_folders_list_every_file_the_suite_wrote(name):
    """Each committed report folder has an inventory that lists every file in it with its current digest, so
    the command that regenerates it replaces them (a file it did not list would be refused as the user's)."""
    from vtcsuite.outputs import INVENTORY, foreign_files

    folder = REPORTS / name
    assert (folder / INVENTORY).is_file()
    assert foreign_files(folder) == []

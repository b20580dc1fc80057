"""Write the inventory of an output folder whose files are known to be the suite's (a maintainer's tool).

The suite replaces or removes only files listed in a folder's inventory (:mod:`vtcsuite.outputs`).
Folders written before inventories existed have none; for the suite's own committed outputs
(``reports/*``, ``vtcsuite/data``), whose provenance is the repository's history, this tool writes
one. Never run it on a folder that may hold a user's files: every file it finds becomes the
suite's. A sub-folder holding ``manifest.json`` (a dataset) gets an inventory of its own, as a render
gives it. Refuses a folder that already has an inventory.

    python tools/adopt_outputs.py reports/theory reports/paper ...
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from vtcsuite.fileio import sha256_file, write_bytes_atomic
from vtcsuite.outputs import INVENTORY, INVENTORY_FORMAT, LEGACY_LOCK, LOCK, is_suite_temporary


def adopt(root: Path) -> int:
    if (root / INVENTORY).exists():
        raise SystemExit(f"{root}: has an inventory already")
    lines = [json.dumps({"format": INVENTORY_FORMAT}, sort_keys=True)]
    n = 0
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        for name in list(dirnames):
            if (d / name / "manifest.json").is_file():
                dirnames.remove(name)
                n += adopt(d / name)
        for name in sorted(filenames):
            p = d / name
            if p.is_symlink() or name in (INVENTORY, LOCK, LEGACY_LOCK) or is_suite_temporary(name):
                continue
            rel = str(p.relative_to(root))
            lines.append((rel, json.dumps({"path": rel, "sha256": sha256_file(p), "size": p.stat().st_size},
                                          sort_keys=True)))
            n += 1
    head, body = lines[0], sorted(lines[1:])
    write_bytes_atomic(root / INVENTORY, ("\n".join([head, *(b for _, b in body)]) + "\n").encode())
    return n


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(f"{arg}: {adopt(Path(arg))} files")

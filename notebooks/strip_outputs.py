"""Strip outputs from the notebooks in place: ``python notebooks/strip_outputs.py [paths]``.

Without arguments, every ``*.ipynb`` next to this script. Removes cell outputs,
sets execution counts to null, drops widget state and per-cell execution
metadata and keeps only the language name of ``language_info``, so that
committed notebooks hold only their sources (``tests/test_notebooks.py``
checks it) and an executed notebook strips back to the committed bytes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat

#: notebook-level metadata keys that only record a session
SESSION_METADATA = ("widgets",)
#: cell-level metadata keys that only record a session
CELL_METADATA = ("execution", "collapsed", "scrolled", "ExecuteTime")


def strip(path: Path) -> bool:
    """Strip one notebook in place; True if it changed."""
    nb = nbformat.read(path, as_version=4)
    before = nbformat.writes(nb)
    for key in SESSION_METADATA:
        nb.metadata.pop(key, None)
    if "language_info" in nb.metadata:  # the kernel fills in its Python version
        nb.metadata["language_info"] = {"name": nb.metadata["language_info"].get("name", "python")}
    for cell in nb.cells:
        for key in CELL_METADATA:
            cell.metadata.pop(key, None)
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    after = nbformat.writes(nb)
    if after != before:
        path.write_text(after + "\n", encoding="utf-8")
    return after != before


def main(argv: list[str]) -> int:
    paths = [Path(p) for p in argv] or sorted(Path(__file__).parent.glob("*.ipynb"))
    for path in paths:
        print(f"{path}: {'stripped' if strip(path) else 'clean'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

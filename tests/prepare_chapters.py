"""Turn the MyST-markdown chapters into notebooks that nbval can run quickly.

    python tests/prepare_chapters.py OUT_DIR [CHAPTER ...]

Each chapter in chapters/ is read with jupytext, its `parameters` cell is overridden with the
chapter's fast parameters from tests/chapter_parameters/<chapter>.json (papermill's own injection, so the
notebook is exactly what `papermill -p ...` would run), and written to OUT_DIR as .ipynb.
"""

import json
import sys
from pathlib import Path

import jupytext
import nbformat
from papermill.parameterize import parameterize_notebook

ROOT = Path(__file__).resolve().parents[1]
FAST_PARAMETERS = ROOT / "tests" / "chapter_parameters"


def prepare(chapter: Path, out_dir: Path) -> Path:
    notebook = jupytext.read(chapter)
    # What papermill's own loader (papermill.iorw.load_notebook_node) guarantees and
    # parameterize_notebook relies on: a tags list on every cell, a papermill entry in the metadata.
    for cell in notebook.cells:
        cell.metadata.setdefault("tags", [])
    notebook.metadata.setdefault("papermill", {"parameters": {}})
    if not any("parameters" in cell.metadata.get("tags", []) for cell in notebook.cells):
        raise SystemExit(f"{chapter.name} has no cell tagged 'parameters'")
    fast = FAST_PARAMETERS / f"{chapter.stem}.json"
    parameters = json.loads(fast.read_text()) if fast.exists() else {}
    notebook = parameterize_notebook(notebook, parameters)
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                       "language": "python"}
    out = out_dir / f"{chapter.stem}.ipynb"
    nbformat.write(notebook, out)
    return out


def main(argv: list[str]) -> None:
    out_dir = Path(argv[0])
    out_dir.mkdir(parents=True, exist_ok=True)
    chapters = [Path(a) for a in argv[1:]] or sorted((ROOT / "chapters").glob("[0-9]*.md"))
    for chapter in chapters:
        print(prepare(chapter, out_dir))


if __name__ == "__main__":
    main(sys.argv[1:])

"""Drop the cached execution of the chapters that read results/ when results/ has changed.

    python book/forget_stale_results.py

`make book` runs this before building. Jupyter Book caches a chapter's outputs by its source
code, so a chapter that reads committed runs (its front matter says `minirl: {reads: results}`)
would keep showing the runs it saw when it last ran, however many runs were committed since.
This script keeps a fingerprint of the run files under results/ beside the cache and, when it
changes, removes those chapters from the cache and marks their sources as modified (their
modification time), so that Sphinx reads them again and the build runs them again: without the
second step, Sphinx would keep the pages of unchanged sources as they were.
"""

import hashlib
import os
import sys
from pathlib import Path

import jupytext

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "book" / "_build" / ".jupyter_cache"
FINGERPRINT = ROOT / "book" / "_build" / "results.fingerprint"
RUN_FILES = ("*.json", "*.csv", "*.safetensors")  # what a chapter may read of a run


def fingerprint(results: Path) -> str:
    """A hash of the names and contents of every run file under `results`."""
    digest = hashlib.sha256()
    files = sorted({f for pattern in RUN_FILES for f in results.rglob(pattern)
                    if f.is_file() and not f.name.startswith("checkpoint")})  # no chapter reads those
    for file in files:
        digest.update(str(file.relative_to(results)).encode())
        digest.update(hashlib.sha256(file.read_bytes()).digest())
    return digest.hexdigest()


def readers() -> list[str]:
    """The chapters whose front matter says that they read results/."""
    return [chapter.name for chapter in sorted((ROOT / "chapters").glob("[0-9]*.md"))
            if jupytext.read(chapter).metadata.get("minirl", {}).get("reads") == "results"]


def main() -> None:
    current = fingerprint(ROOT / "results")
    if FINGERPRINT.exists() and FINGERPRINT.read_text() == current:
        return
    if CACHE.exists():
        from jupyter_cache import get_cache

        cache, names = get_cache(str(CACHE)), set(readers())
        stale = [record for record in cache.list_cache_records() if Path(record.uri).name in names]
        for record in stale:
            cache.remove_cache(record.pk)
        for name in names:  # Sphinx re-reads a source whose modification time is newer
            os.utime(ROOT / "chapters" / name)
        if stale:
            print(f"results/ changed: {', '.join(sorted(names))} will run again", file=sys.stderr)
    FINGERPRINT.parent.mkdir(parents=True, exist_ok=True)
    FINGERPRINT.write_text(current)


if __name__ == "__main__":
    main()

"""`make book`, quietly: Jupyter Book's build with one line per chapter instead of its chatter.

Runs `jupyter-book build book --warningiserror --keep-going` (warnings stay errors), reading the
chapters in parallel (see PARALLEL_JUPYTER_BOOK), and keeps its whole output in build/book.log.
While it runs, it prints one line per chapter notebook: run now, with the seconds it took, or taken
from the execution cache, with the seconds it took when it ran. When the build fails, it prints the
whole log except the kernels' "running over TCP without encryption" warnings, so that errors and
tracebacks show in full. Its exit status is Jupyter Book's.

    python book/build.py [BOOK_DIR] [--log FILE] [JUPYTER_BOOK_OPTION ...]

Options after BOOK_DIR other than --log go to `jupyter-book build` as they are (`make results`
passes its --toc, --config and --path-output this way).
"""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

# Every kernel that Jupyter Book starts prints this once; it says nothing about the book.
NOISE = re.compile(r"Kernel is running over TCP without encryption")
# myst-nb's messages, each prefixed with the notebook's path by Sphinx.
RAN = re.compile(r"^(?P<path>\S+): Executed notebook in (?P<seconds>[\d.]+) seconds")
CACHED = re.compile(r"^(?P<path>\S+): Using cached notebook: ID=(?P<id>\d+)")


# Jupyter Book 1's command line builds with one Sphinx process, though its build_sphinx takes
# `jobs`: with two, Sphinx reads (and myst-nb runs) two chapters at a time. This runs the command
# line with `jobs` set, the first argument (MINIRL_BOOK_JOBS, by default the cores we may use).
PARALLEL_JUPYTER_BOOK = (
    "import functools, sys; import jupyter_book.sphinx as sphinx; "
    "sphinx.build_sphinx = functools.partial(sphinx.build_sphinx, jobs=int(sys.argv.pop(1))); "
    "from jupyter_book.cli.main import main; sys.argv[0] = 'jupyter-book'; main()")


def execution_cache(output: Path) -> Path:
    """Where myst-nb keeps its execution cache for a book built into `output`/_build."""
    return output / "_build" / ".jupyter_cache"


def create_execution_cache(cache_dir: Path) -> None:
    """Create myst-nb's execution cache (a SQLite database) before Sphinx forks its readers:
    two of them creating it at once fail with "table nbcache already exists"."""
    from jupyter_cache import get_cache

    get_cache(str(cache_dir)).db  # noqa: B018 (the property creates the database)


def cached_seconds(cache_dir: Path, record_id: int) -> float | None:
    """How long the cached notebook `record_id` ran when it was cached (None when unknown)."""
    try:
        from jupyter_cache import get_cache

        return get_cache(str(cache_dir)).get_cache_record(record_id).data.get("execution_seconds")
    except Exception:  # a summary line is not worth failing the build for
        return None


def chapter_line(line: str, book: Path, output: Path) -> str | None:
    """The one summary line for myst-nb's message `line`, or None when it is not about a notebook."""
    if match := RAN.match(line):
        seconds = float(match["seconds"])
        return f"book: {name(match['path'], book):32s} ran     {seconds:6.1f} s"
    if match := CACHED.match(line):
        seconds = cached_seconds(execution_cache(output), int(match["id"]))
        took = f"{seconds:6.1f} s when it ran" if seconds is not None else ""
        return f"book: {name(match['path'], book):32s} cached  {took}"
    return None


def name(path: str, book: Path) -> str:
    try:
        return str(Path(path).relative_to(book.absolute()).with_suffix(""))
    except ValueError:
        return path


def main(argv: list[str]) -> int:
    book = Path(argv[0] if argv else "book")
    options = list(argv[1:])
    log_path = Path("build") / "book.log"
    if "--log" in options:
        at = options.index("--log")
        log_path = Path(options[at + 1])
        del options[at:at + 2]
    output = Path(options[options.index("--path-output") + 1]) if "--path-output" in options else book
    log_path.parent.mkdir(parents=True, exist_ok=True)
    jobs = os.environ.get("MINIRL_BOOK_JOBS") or str(len(os.sched_getaffinity(0)))
    create_execution_cache(execution_cache(output))
    command = [sys.executable, "-c", PARALLEL_JUPYTER_BOOK, jobs, "build", str(book),
               "--warningiserror", "--keep-going", *options]
    start = time.monotonic()
    lines = []
    with open(log_path, "w") as log, subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}) as build:
        for line in build.stdout:
            log.write(line)
            lines.append(line)
            if summary := chapter_line(line.strip(), book, output):
                print(summary, flush=True)
    seconds = time.monotonic() - start
    if build.returncode != 0:
        sys.stdout.writelines(line for line in lines if not NOISE.search(line))
        print(f"book: FAILED (exit status {build.returncode}) after {seconds:.0f} s; "
              f"the whole output is in {log_path}")
        return build.returncode
    print(f"book: built {output}/_build/html in {seconds:.0f} s (the whole output is in {log_path})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Which code trained a committed run, and is it the code in your working tree?

    python -m minirl.code_identity [--results DIR]       each committed run: same code as yours?
    python -m minirl.code_identity --backfill [--results DIR]

Every run records in its config.json, under `provenance.code`, the SHA-256 of each minirl source
file it imported. A chapter that shows committed runs compares the agent's own file (`td3.py`
for TD3) with the one in the working tree, and counts it as the same code when

- its bytes are the ones that trained the run (the recorded hash), or
- `minirl check-results` reran the run, or another seed of its group (the same folder
  `<env>/<algo>[_<variant>]/`, so the same config but for its seed, which selects no code path),
  with these bytes and got the same first episodes, row for row (a refactor changes the file,
  not what it computes); the check records the hashes it verified in
  `results/verified_code.json`, or
- `minirl check-results --by-equivalence` found that these bytes give, on the machine of the
  check, the same first episodes as bytes already accepted for the group (a version of the file
  in git history), both run there under the CPU settings the run recorded: for a run trained
  without the CPU settings on another CPU, which no rerun reproduces elsewhere. Its entry in
  `results/verified_code.json` is like the others ("file", "sha256"), plus "method" and
  "equivalent_to" (the accepted hash) saying how; it is read the same way.

Both are plain SHA-256 comparisons of the whole file. Presets are not in the agent file (they
are data, src/minirl/presets/<algo>.toml, and every run records all its values in config.json),
so a new or changed preset changes no agent file's hash.

Otherwise the chapter says, above its figure, that the runs came from other code, shows the
diff of the agent file and gives the command that trains the reader's own version. `file_diff`
renders the diff of two agent files (`diff ddpg.py td3.py`) with repository paths, for the
chapters that show one. Only the
agent file is compared: an edit of a shared module (nets.py, replay.py, training.py) is what
`make check-results` and `make test` catch.

Runs committed before provenance recorded hashes get them from their recorded commit
(`--backfill`): the agent file and the minirl modules it imports, transitively, at that commit,
marked as computed afterwards. A run trained from a tree with uncommitted changes gets none.
"""

import argparse
import ast
import difflib
import hashlib
import html
import json
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from minirl import algorithms, rundir

PACKAGE = Path(__file__).resolve().parent
REPO = PACKAGE.parents[1]
VERIFIED = "verified_code.json"  # in the results folder, written by `minirl check-results`
BACKFILLED = "computed afterwards from git_commit: the agent file and the minirl modules it imports"


def agent_file(algo: str) -> str:
    """The file name of the agent's module: "td3.py" for td3, "random_agent.py" for random."""
    algorithms.get(algo)  # an unknown name is refused with the list of known ones
    return algorithms.MODULES[algo].rpartition(".")[2] + ".py"


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def working_tree_hash(algo: str) -> str:
    return sha256((PACKAGE / agent_file(algo)).read_bytes())


def _git(*args: str) -> bytes | None:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout if out.returncode == 0 else None


def file_at(commit: str, name: str) -> bytes | None:
    """The bytes of src/minirl/<name> at `commit`, or None (no git, unknown commit, no file)."""
    return _git("show", f"{commit}:src/minirl/{name}")


# --- what the committed runs recorded, and what check-results verified ---------------------------
def run_key(folder: Path, results: Path) -> str:
    """"BipedalWalker-v3/td3/seed0": the run's place under the results folder."""
    return rundir.RunKey.parse(Path(folder).resolve().relative_to(Path(results).resolve())).key


def read_verified(results: Path) -> dict[str, list[dict]]:
    path = Path(results) / VERIFIED
    return json.loads(path.read_text()) if path.exists() else {}


def record_verified(results: Path, key: str, entry: dict) -> None:
    """Add `entry` (file, sha256, commit, episodes, checked_utc) to the run's verified hashes."""
    verified = read_verified(results)
    entries = [e for e in verified.get(key, []) if e["sha256"] != entry["sha256"]]
    verified[key] = [*entries, entry]
    rundir.write_json(Path(results) / VERIFIED, dict(sorted(verified.items())))


@dataclass
class RunCode:
    """One committed run's agent file against the working tree's."""

    key: str
    file: str
    recorded: str | None  # the hash the run recorded (or was backfilled with), if any
    verified: list[dict]  # check-results' entries for the run
    commits: list[str]  # commits whose file may be the run's: its own, then the verified ones

    def accepts(self, digest: str) -> bool:
        return digest == self.recorded or any(e["sha256"] == digest for e in self.verified)


def run_code(folder: Path, results: Path, algo: str, verified_by_key: dict) -> RunCode:
    """What run `folder` recorded, and its entries of `verified_by_key` (`read_verified`)."""
    record = json.loads((Path(folder) / rundir.CONFIG).read_text())
    provenance = record.get("provenance", {})
    name = agent_file(algo)
    key = run_key(folder, results)
    group = rundir.RunKey.parse(key).group
    verified = [e for k, entries in sorted(verified_by_key.items(), key=lambda kv: kv[0] != key)
                if k == key or k.rpartition("/")[0] == group for e in entries]
    commits = [c for c in [provenance.get("git_commit"), *(e.get("commit") for e in verified)] if c]
    return RunCode(key, name, provenance.get("code", {}).get(name), verified, commits)


@dataclass
class CodeCheck:
    """The verdict for an algorithm's shown runs: same code as the working tree, or which differ."""

    algo: str
    file: str
    differing: list[RunCode] = field(default_factory=list)
    unknown: list[RunCode] = field(default_factory=list)  # no hash recorded, none verified

    @property
    def same(self) -> bool:
        return not self.differing and not self.unknown

    def reference(self) -> tuple[str, bytes] | None:
        """(commit, bytes) of a version of the agent file that trained (or reproduces) the
        differing runs: HEAD first, as it usually holds the unedited file, then their commits."""
        for run in self.differing:
            for commit in ["HEAD", *reversed(run.commits)]:
                data = file_at(commit, self.file)
                if data is not None and run.accepts(sha256(data)):
                    label = _git("rev-parse", "--short=10", commit)
                    return (label.decode().strip() if label else commit), data
        return None


def check_runs(algo: str, folders: list[Path], results: Path) -> CodeCheck:
    """Compare the working tree's agent file with the code of each run in `folders`."""
    digest = working_tree_hash(algo)
    check = CodeCheck(algo, agent_file(algo))
    verified = read_verified(results)
    for folder in folders:
        run = run_code(folder, results, algo, verified)
        if run.recorded is None and not run.verified:
            check.unknown.append(run)
        elif not run.accepts(digest):
            check.differing.append(run)
    return check


def diff_text(check: CodeCheck) -> str:
    """The unified diff from the runs' version of the agent file to the working tree's."""
    reference = check.reference()
    if reference is None:
        return "(git cannot show the runs' version of the file in this copy of the repository)"
    commit, old = reference
    new = (PACKAGE / check.file).read_text()
    lines = difflib.unified_diff(old.decode().splitlines(keepends=True), new.splitlines(keepends=True),
                                 fromfile=f"src/minirl/{check.file} at {commit} (the runs' code)",
                                 tofile=f"src/minirl/{check.file} (your working tree)")
    return "".join(lines)


def file_diff(old: str, new: str, context: int = 3) -> str:
    """`diff -u src/minirl/<old> src/minirl/<new>` of the working tree, labelled with those
    repository paths (never the absolute paths of the machine that builds the book).

    file_diff("ddpg.py", "td3.py") is the diff the TD3 chapter walks through."""
    old_text, new_text = ((PACKAGE / name).read_text() for name in (old, new))
    lines = difflib.unified_diff(old_text.splitlines(keepends=True), new_text.splitlines(keepends=True),
                                 fromfile=f"src/minirl/{old}", tofile=f"src/minirl/{new}", n=context)
    return "".join(lines)


def train_yours_commands(algo: str, seeds: str = "0", variant: str = "mine") -> tuple[str, str]:
    """The make and CLI commands that train the working tree's agent into its own variant."""
    return (f"make sweep ALGOS={algo} SEEDS={seeds} VARIANT={variant}",
            f"minirl sweep {algo} --seeds {seeds} --variant {variant}")


def notice_html(check: CodeCheck, seeds: str = "0", variant: str = "mine",
                yours: CodeCheck | None = None) -> str:
    """One sentence, the collapsed diff and the command; "" when the runs came from your code.

    `yours`: the check of the variant's runs, when they exist (shown below the committed ones)."""
    if check.same:
        return ""
    name = check.file
    runs = check.differing + check.unknown
    which = "these committed runs" if len(runs) > 1 else "this committed run"
    if check.differing:
        sentence = (f"Your <code>src/minirl/{name}</code> differs from the code that trained "
                    f"{which}: the figure below shows them, not your version.")
    else:
        sentence = (f"The code that trained {which} is not recorded, so this page cannot tell "
                    f"whether it matches your <code>src/minirl/{name}</code>.")
    make, cli = train_yours_commands(check.algo, seeds, variant)
    parts = [f"<p><strong>Note.</strong> {sentence}</p>"]
    if check.differing:
        parts.append(f"<details><summary>The diff of <code>{name}</code></summary>"
                     f"<pre>{html.escape(diff_text(check))}</pre></details>")
    if yours is not None and yours.same:
        parts.append(f"<p>Your version's runs (variant <code>{variant}</code>, trained by this "
                     f"<code>{name}</code>) follow in a second figure.</p>")
    else:
        again = (f"The runs of variant <code>{variant}</code> below came from yet another version of "
                 f"<code>{name}</code>. " if yours is not None else "")
        parts.append(f"<p>{again}Train your version with <code>{make}</code> (or <code>{cli}</code>; "
                     f"add <code>SWEEP_ARGS=\"--episodes 50\"</code> for a shorter try); this page "
                     f"then shows its result below the committed one.</p>")
    return '<div class="admonition warning">' + "".join(parts) + "</div>"


# --- backfill: hashes for runs committed before provenance recorded them -------------------------
def _imports(source: bytes) -> set[str]:
    """The minirl modules that a module's source imports (by file name)."""
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "minirl":
                names.update(alias.name for alias in node.names)
            elif node.module.startswith("minirl."):
                names.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            names.update(a.name.split(".")[1] for a in node.names if a.name.startswith("minirl."))
    return {f"{n}.py" for n in names}


def hashes_at(commit: str, algo: str) -> dict[str, str] | None:
    """SHA-256 of the agent file and the minirl modules it imports, transitively, at `commit`."""
    todo, hashes = [agent_file(algo)], {}
    while todo:
        name = todo.pop()
        if name in hashes:
            continue
        data = file_at(commit, name)
        if data is None:
            if name == agent_file(algo):
                return None
            continue  # `from minirl import x` of something that is not a module
        hashes[name] = sha256(data)
        todo.extend(_imports(data) - hashes.keys())
    return dict(sorted(hashes.items()))


def backfill(results: Path) -> list[str]:
    """Give each committed run without `provenance.code` its hashes from its commit; returns
    one line per run that was changed or could not be."""
    lines = []
    for run in rundir.committed_runs(results):
        config = run.path(results) / rundir.CONFIG
        record = json.loads(config.read_text())
        provenance = record.setdefault("provenance", {})
        if provenance.get("code"):
            continue
        key = run_key(config.parent, results)
        if provenance.get("git_dirty") is not False or not provenance.get("git_commit"):
            lines.append(f"{key}: trained from a tree with uncommitted changes; no hash recorded")
            continue
        hashes = hashes_at(provenance["git_commit"], record["algo"])
        if hashes is None:
            lines.append(f"{key}: git cannot show {provenance['git_commit'][:10]}; left alone")
            continue
        provenance["code"], provenance["code_from"] = hashes, BACKFILLED
        rundir.write_json(config, record)
        lines.append(f"{key}: {len(hashes)} hashes from {provenance['git_commit'][:10]}")
    return lines


def status_lines(results: Path) -> list[str]:
    lines = []
    for run in rundir.committed_runs(results):
        config = run.path(results) / rundir.CONFIG
        algo = json.loads(config.read_text())["algo"]
        check = check_runs(algo, [config.parent], results)
        verdict = ("same code as yours" if check.same else
                   "code not recorded" if check.unknown else f"your {check.file} differs")
        lines.append(f"{run_key(config.parent, results)}: {verdict}")
    return lines


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m minirl.code_identity",
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument("--results", default=str(REPO / "results"))
    parser.add_argument("--backfill", action="store_true",
                        help="record hashes for committed runs that lack them, from their commit")
    args = parser.parse_args(argv)
    results = Path(args.results)
    print("\n".join(backfill(results) if args.backfill else status_lines(results)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

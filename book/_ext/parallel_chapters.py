"""Two chapters at a time: the book's build reads (and so runs) its notebooks in parallel.

Running the chapters is most of `make book` (about ten minutes on one core of a laptop), and
Sphinx reads documents in parallel processes when it is given jobs (book/build.py gives it one per
core) and every extension says it is safe to. Two extensions that Jupyter Book always loads say
nothing, so Sphinx warns and reads serially (and the warning fails a `-W` build). Neither keeps
state from reading a document:

- sphinx_multitoc_numbering replaces TocTreeCollector.assign_section_numbers, which Sphinx calls
  in the main process once every document has been read;
- sphinx_jupyterbook_latex adds nodes and a transform for the LaTeX builder.

This extension says so for them, once every extension has been set up. And sphinx-proof (the
algorithm boxes) says it is safe but its domain cannot merge what two processes read: it keeps
nothing of its own there (its proofs live in env.proof_list, which sphinx-proof merges itself on
env-merge-info), so its merge has nothing to do. Each chapter runs in a temporary folder of its
own, so two of them never write the same file.
"""

SAFE_WITHOUT_SAYING = ("sphinx_multitoc_numbering", "sphinx_jupyterbook_latex")


def declare_parallel_safe(app) -> None:
    for name in SAFE_WITHOUT_SAYING:
        extension = app.extensions.get(name)
        if extension is not None and extension.parallel_read_safe is None:
            extension.parallel_read_safe = True


def deal_alternately(app, env, docnames: list[str]) -> None:
    """Sphinx hands each reader a run of consecutive documents, and the long chapters (tabular,
    TD3, SAC, PPO: a live training run each) sit next to each other: dealt alternately, each
    reader gets a share of them."""
    docnames[:] = docnames[0::2] + docnames[1::2]


def merge_nothing(domain, docnames, otherdata) -> None:
    """ProofDomain's data holds only what every Domain has; sphinx-proof merges its proofs."""


def setup(app):
    from sphinx_proof.domain import ProofDomain

    if "merge_domaindata" not in ProofDomain.__dict__:
        ProofDomain.merge_domaindata = merge_nothing
    app.connect("builder-inited", declare_parallel_safe)
    app.connect("env-before-read-docs", deal_alternately)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

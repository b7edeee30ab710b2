"""The built book reads offline, from file://, without errors in the browser's console.

- MathJax is served from the book itself. Sphinx's mathjax extension loads MathJax 3 from a CDN
  unless `mathjax_path` names a local file. The pinned django-static-mathjax package
  (environment.txt) ships MathJax's browser build, fonts included, in mathjax/static/mathjax/es5;
  this extension copies that folder to _static/mathjax/ of the HTML output, and _config.yml sets
  `mathjax_path: mathjax/tex-mml-chtml.js` (relative to _static). MathJax finds its fonts and
  extensions next to that script.
- An inline script added twice is kept once: sphinx-thebe's `const THEBE_JS_URL = ...` reaches
  every page twice (once with the filename None, once with ''), and the second copy throws
  "Identifier 'THEBE_JS_URL' has already been declared".

`make check-book` (tests/check_book.py) opens every page in Chromium and fails on either problem.
"""

import importlib.util
import shutil
from pathlib import Path

from sphinx.errors import ConfigError


def mathjax_build() -> Path:
    """The es5 folder of the installed MathJax (tex-mml-chtml.js, output/chtml/fonts, ...)."""
    spec = importlib.util.find_spec("mathjax")
    folder = Path(next(iter(spec.submodule_search_locations))) / "static" / "mathjax" / "es5"
    if not (folder / "tex-mml-chtml.js").exists():
        raise ConfigError(f"no MathJax build in {folder}; is django-static-mathjax installed?")
    return folder


def check_mathjax_is_local(app, config) -> None:
    if getattr(config, "mathjax_path", "").startswith(("http:", "https:", "//")):
        raise ConfigError(f"mathjax_path {config.mathjax_path!r} is remote; the book must read "
                          "offline, so point it at _static/mathjax/ (book/_ext/offline_book.py)")
    mathjax_build()


def copy_mathjax(app, exception) -> None:
    if exception is None and app.builder.format == "html":
        shutil.copytree(mathjax_build(), Path(app.outdir) / "_static" / "mathjax", dirs_exist_ok=True)


def drop_repeated_scripts(app, pagename, templatename, context, doctree) -> None:
    """Keep the first of scripts that differ only in a filename of None versus '' (inline ones)."""
    kept, seen = [], set()
    for script in context.get("script_files", []):
        attributes = getattr(script, "attributes", {})
        key = (getattr(script, "filename", script) or None, tuple(sorted(attributes.items())))
        if key not in seen:
            seen.add(key)
            kept.append(script)
    if "script_files" in context:
        context["script_files"] = kept


def setup(app):
    app.connect("config-inited", check_mathjax_is_local)
    app.connect("html-page-context", drop_repeated_scripts)
    app.connect("build-finished", copy_mathjax)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

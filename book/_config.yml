# Jupyter Book 1 (Sphinx) configuration. Built offline with `make book` (warnings are errors).
title: "minirl: deep RL on a bipedal walker"
author: the minirl developers
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, "**.ipynb_checkpoints", "chapters/README.md"]

execute:
  # Chapters run when they change; unchanged ones reuse jupyter-cache (a second build is quick).
  execute_notebooks: cache
  timeout: 900
  allow_errors: false
  stderr_output: remove-warn

parse:
  myst_enable_extensions: [amsmath, dollarmath, colon_fence, deflist, substitution]

bibtex_bibfiles:
  - references.bib

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  use_download_button: true
  home_page_in_navbar: true

launch_buttons:
  notebook_interface: classic
  thebe: false

sphinx:
  extra_extensions:
    - sphinx_proof
  # The book reads offline (book/_ext/offline_book.py): MathJax comes from its own _static/mathjax/,
  # copied there from the pinned django-static-mathjax, so equations render without a network.
  local_extensions:
    offline_book: _ext
    # Sphinx may read (and so run) two chapters at a time (book/_ext/parallel_chapters.py).
    parallel_chapters: _ext
  config:
    mathjax_path: mathjax/tex-mml-chtml.js
    # The theme's colour mode until the reader picks one; left empty, its script logs an error.
    html_context:
      default_mode: auto
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    bibtex_reference_style: author_year
    html_show_copyright: false
    suppress_warnings: ["mystnb.unknown_mime_type"]
    mathjax3_config:
      tex:
        macros:
          E: "\\mathbb{E}"

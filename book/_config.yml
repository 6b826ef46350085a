# Jupyter Book 1 (Sphinx) configuration of the PPO-CMA book.
#
# The chapters are MyST-markdown notebooks (jupytext `format_name: myst`); everything below is
# Sphinx configuration, so a later move to Jupyter Book 2 (MyST-MD) is a change of this file and
# _toc.yml only.  The build is fully offline: MathJax is served from the book's own _static folder
# (the sphinx-mathjax-offline package), ipywidgets' embed scripts are not added, and there are no
# launch, Thebe, comment or analytics buttons that would reach the network.
#
# `make book` (scripts/build_book.py) executes every chapter once with nbclient and builds the
# site from the executed notebooks (execute_notebooks is switched to "off" for that build).  Plain
# `jupyter-book build book/` also works and executes the chapters itself ("force" below).

title: "PPO-CMA, an executable book"
author: "The ppocma project, after Hämäläinen, Babadi, Ma and Lehtinen (MLSP 2020)"
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, Thumbs.db, .DS_Store, "**.ipynb_checkpoints", "static/**", "results/**", "README.md"]

execute:
  execute_notebooks: force
  timeout: 600
  allow_errors: false
  stderr_output: show

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - dollarmath
    - substitution

bibtex_bibfiles:
  - references.bib

html:
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  extra_footer: "Built offline from MyST-markdown notebooks; every figure and number comes from a run made while building."

launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: ""
  jupyterhub_url: ""
  colab_url: ""
  deepnote_url: ""
  thebe: false

sphinx:
  # book/_ext/lean_site.py: no _sources copies, MathJax trimmed to what the pages load (the site's
  # size budget is 50 MB, checked by tests/test_book.py).
  local_extensions:
    lean_site: _ext
  config:
    # Jupyter Book's default extensions without sphinx_thebe (Thebe needs a network, and with
    # Sphinx 7.4 its inline script is added twice: a JavaScript error on every page), plus
    # sphinx-mathjax-offline, which copies MathJax 3 into _static/mathjax and points mathjax_path
    # there (CHTML output; its web fonts load from the same folder, also from file://).
    extensions:
      - sphinx_togglebutton
      - sphinx_copybutton
      - myst_nb
      - jupyter_book
      - sphinx_comments
      - sphinx_external_toc
      - sphinx.ext.intersphinx
      - sphinx_design
      - sphinx_book_theme
      - sphinxcontrib.bibtex
      - sphinx-mathjax-offline
      - lean_site
      # The reference part's API pages (book/reference/api_*.md, written by scripts/api_pages.py):
      # autodoc reads the docstrings of the installed ppocma and ppocma_viz, napoleon their NumPy
      # sections.  They are listed here, not under `sphinx: extra_extensions`, because this list
      # replaces Jupyter Book's, and with it anything extra_extensions adds (`jupyter-book config
      # sphinx book/` shows extra_extensions dropped while config.extensions is set).
      - sphinx.ext.autodoc
      - sphinx.ext.napoleon
    # The theme's light/dark switch needs a valid default ("" logs an error in the console).
    html_context:
      default_mode: light
    # A cell's Markdown output (display(Markdown(...)), glue of a Markdown value) is parsed as MyST,
    # like the prose: myst-nb's default, plain CommonMark, has no tables, so a table printed as
    # Markdown would show its pipes and dashes as one paragraph.
    nb_render_markdown_format: myst
    # No ipywidgets embed scripts: they would be fetched from a CDN by the reader's browser.
    nb_ipywidgets_js: {}
    # A live slider panel cannot run in a static page: show its static fallback output instead.
    nb_mime_priority_overrides:
      - [html, application/vnd.jupyter.widget-view+json, null]
    html_show_sourcelink: false
    # The API pages show this project's docstrings, in source order; a method without one is left
    # out rather than shown with its base class's (gymnasium's Env.step, say).
    autodoc_inherit_docstrings: false
    autodoc_member_order: bysource
    # Figures and tables numbered per chapter (Fig. 3.2, Table 8.1), so that the book's numbers cannot be
    # read as the paper's; the preface's own figures are numbered 0.N by book/_ext/lean_site.py.
    numfig: true
    numfig_secnum_depth: 1
    numfig_format:
      figure: "Fig. %s"
      table: "Table %s"
      code-block: "Listing %s"
      section: "Chapter %s"
    # The viewer's exported scenes (book/static/viewer/*.html) are copied to the site's root, so
    # a page links them as viewer/NAME.html.
    html_extra_path: [static]

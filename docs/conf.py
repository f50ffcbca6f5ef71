"""Sphinx configuration of the tpqp documentation.

Build (from the repository root, with the ``docs`` extra installed)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The notebooks are rendered as stored (``TPQP_DOCS_EXECUTE=1`` executes them
during the build instead); the CLI page runs ``tpqp``'s own argument parser.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import os
import sys

from docutils import nodes
from docutils.parsers.rst import Directive
from docutils.statemachine import StringList
from sphinx.ext import autosummary
from sphinx.ext.autosummary import Autosummary

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)

import tpqp  # noqa: E402

project = "tpqp"
author = "tpqp developers"
copyright = "tpqp developers, Apache-2.0"
release = tpqp.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "myst_nb",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = [
    "_build",
    "notebooks/README.md",
    "notebooks/strip_outputs.py",
    "**/.ipynb_checkpoints",
]
templates_path = ["_templates"]

# Markdown pages: $...$ and $$...$$ maths, definition lists, heading anchors.
myst_enable_extensions = ["dollarmath", "amsmath", "deflist", "colon_fence"]
myst_heading_anchors = 3

# Notebooks: stored as committed; executing them needs the `all` extra and
# minutes, so it is opt-in.
nb_execution_mode = "force" if os.environ.get("TPQP_DOCS_EXECUTE") == "1" else "off"
nb_execution_timeout = 600
nb_execution_raise_on_error = True

# API reference from the docstrings (Google style, shapes and units in Args).
autosummary_generate = True
autosummary_imported_members = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
# A package page documents what its own modules define, not its re-exports
# (those would be documented twice); the API index lists the re-exports.
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True
# The backends document their keyword options in an "Options:" section.
napoleon_custom_sections = [("Options", "params_style")]

html_theme = "furo"
html_title = f"tpqp {release}"


def _modules_first(import_by_name):  # type: ignore[no-untyped-def]
    """Resolve ``tpqp.certify`` and ``tpqp.recommend`` to their modules.

    The package re-exports the functions ``certify`` and ``recommend`` under the
    names of the modules that define them, and autosummary looks a name up as an
    attribute first: without this it documents the functions on the modules'
    pages and loses the modules (their docstrings, classes and data).
    """

    def resolve(name: str, grouped_exception: bool = True):  # type: ignore[no-untyped-def]
        obj, parent, modname = import_by_name(name, grouped_exception)
        if "." in name and not inspect.ismodule(obj):
            try:
                return importlib.import_module(name), None, name
            except ImportError:
                pass
        return obj, parent, modname

    return resolve


autosummary._import_by_name = _modules_first(autosummary._import_by_name)


class TpqpHelp(Directive):
    """``.. tpqp-help:: [COMMAND]``: the output of ``tpqp [COMMAND] --help``."""

    optional_arguments = 1

    def run(self) -> list[nodes.Node]:
        from tpqp.cli import build_parser

        os.environ["COLUMNS"] = "88"
        parser = build_parser()
        if self.arguments:
            actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
            parser = actions[0].choices[self.arguments[0]]
        text = parser.format_help()
        return [nodes.literal_block(text, text, language="text")]


class TpqpPublicApi(Autosummary):
    """``.. tpqp-public-api::`` (in reStructuredText): a summary table of ``tpqp.__all__``.

    Each name links to where it is defined (``tpqp.Level`` to
    ``tpqp.level.Level``), so the table follows the package when a name moves.
    """

    required_arguments = 0
    has_content = False

    def run(self) -> list[nodes.Node]:
        names = []
        for name in tpqp.__all__:
            obj = getattr(tpqp, name)
            module = getattr(obj, "__module__", None)
            if module and module.startswith("tpqp") and hasattr(obj, "__qualname__"):
                names.append(f"~{module}.{obj.__qualname__}")
        self.content = StringList(names)
        return super().run()


def setup(app):  # type: ignore[no-untyped-def]
    app.add_directive("tpqp-help", TpqpHelp)
    app.add_directive("tpqp-public-api", TpqpPublicApi)

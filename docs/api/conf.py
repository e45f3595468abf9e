"""Sphinx configuration of the API reference, built from the docstrings of the installed package.

Build (the tests do, with warnings as errors): ``python -m sphinx -W --keep-going -b html docs/api docs/api/_build``.
"""

import vssea

project = "vssea"
author = "the vssea authors"
release = version = vssea.__version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
# Google-style sections (Args, Returns, Raises) in the Python layer; the extension module's
# documentation is its Rust doc comments, which PyO3 makes the objects' __doc__.
napoleon_google_docstring = True
napoleon_numpy_docstring = False
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": True}
autodoc_typehints = "description"
# The type aliases of vssea.types print as their names, not as expanded Literals.
autodoc_type_aliases = {
    **{
        name: f"vssea.types.{name}"
        for name in ("Mode", "ExperimentName", "PanelName", "ProfileArg", "SpringModel", "GainsArg", "Wall", "SensorOptions")
    },
    "ArrayLike": "numpy.typing.ArrayLike",
    "FloatArray": "vssea._arrays.FloatArray",
}
exclude_patterns = ["_build"]


def _skip_binding_reexports(app, what, name, obj, skip, options):
    """A module that re-exports a class of the extension module (``vssea._core``) does not
    document it again: each such class has one entry (``vssea.ActuatorConfig``,
    ``vssea.device.DeviceConfig``, the errors), written with an explicit directive."""
    if what == "module" and getattr(obj, "__module__", None) in ("_core", "vssea._core"):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_binding_reexports)


html_theme = "alabaster"
html_title = f"vssea {release} API reference"

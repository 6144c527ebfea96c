"""The optional packages behind some flags, and the one line that says which extra installs one.

``missing(module, what)`` is None when ``module`` can be imported, else the sentence naming the
pyproject extra (``[project.optional-dependencies]``) that brings it; a command prints it and
exits 2 before any work. ``extra_of`` maps an import that failed anyway (``deploy.cli`` catches a
``ModuleNotFoundError`` of a known package) to the same sentence.
"""

from __future__ import annotations

import importlib.util

DISTRIBUTION = "lola-rca"
#: importable module -> (pyproject extra, the package's name for people)
EXTRAS: dict[str, tuple[str, str]] = {
    "matplotlib": ("plots", "matplotlib"),
    "av": ("plots", "PyAV"),
    "distributed": ("cluster", "Dask distributed"),
}


def install_hint(extra: str) -> str:
    return f"pip install '{DISTRIBUTION}[{extra}]' (in a checkout: pip install -e '.[{extra}]')"


def available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a broken parent package, or a module without a spec
        return False


def missing(module: str, what: str) -> str | None:
    """None when ``module`` is there; else '<what> needs <package>, which is not installed: ...'."""
    if available(module):
        return None
    return text(module, what)


def text(module: str, what: str) -> str:
    extra, name = EXTRAS[module]
    return f"{what} needs {name}, which is not installed: {install_hint(extra)}"


def extra_of(exc: ModuleNotFoundError) -> str | None:
    """The known optional package behind ``exc`` (its top-level module), or None."""
    top = (exc.name or "").split(".", 1)[0]
    return top if top in EXTRAS else None

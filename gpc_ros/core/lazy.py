"""A module imported at its first use, at no cost per call afterwards.

``scipy.linalg`` costs 0.2-0.5 s to import (its package ``__init__`` loads most of SciPy's
array API layer), and every node process imports :mod:`gpc_ros.control.gpc` and
:mod:`gpc_ros.control.pole_placement` through :mod:`gpc_ros.scenario.stack`, although only a
controller running
GPC or PP ever calls LAPACK. :func:`lazy_module` puts a stand-in under the module's global name;
the first attribute read imports the real module and puts it under that name in place of the
stand-in, so later calls look up the module itself, as after a plain ``import``.
"""

from __future__ import annotations

import importlib
from typing import Any


class _LazyModule:
    """Stand-in for a module until its first attribute read (see :func:`lazy_module`)."""

    def __init__(self, name: str, namespace: dict[str, Any], alias: str) -> None:
        self._lazy_name = name
        self._lazy_namespace = namespace
        self._lazy_alias = alias

    def __getattr__(self, attribute: str) -> Any:
        module = importlib.import_module(self._lazy_name)
        if self._lazy_namespace.get(self._lazy_alias) is self:
            self._lazy_namespace[self._lazy_alias] = module
        return getattr(module, attribute)

    def __repr__(self) -> str:
        return f'<module {self._lazy_name!r}, imported at first use>'


def lazy_module(name: str, namespace: dict[str, Any], alias: str) -> Any:
    """A stand-in for module ``name``, meant to be bound to ``namespace[alias]``.

    Parameters
    ----------
    name
        The module to import at first use, for example ``'scipy.linalg.lapack'``.
    namespace
        The importing module's ``globals()``.
    alias
        The global name the stand-in is bound to; the module replaces it there at first use.

    Examples
    --------
    >>> lapack = lazy_module('scipy.linalg.lapack', globals(), 'lapack')
    """
    return _LazyModule(name, namespace, alias)

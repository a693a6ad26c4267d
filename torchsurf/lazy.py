"""Packages whose public names load on first use (PEP 562), so that ``torchsurf --help`` and a
CLI call that stops at its argument or output checks never import torch, scipy or matplotlib.

A package calls :func:`lazy_package` in its ``__init__`` with the submodule of each public name;
``from torchsurf.restoration import denoise`` then imports ``.pipeline`` at that moment and
returns the same object an eager import did.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from collections.abc import Iterable, Mapping


class _LazyPackage(types.ModuleType):
    """A package module that imports a public name's submodule when the name is first read."""

    _lazy_names: dict[str, str]

    def __getattr__(self, name: str):
        module = self._lazy_names.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module, self.__name__), name)
        elif importlib.util.find_spec(f"{self.__name__}.{name}") is not None:  # ``pkg.submodule``
            value = importlib.import_module(f"{self.__name__}.{name}")
        else:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        super().__setattr__(name, value)
        return value

    def __setattr__(self, name: str, value) -> None:
        # The import system binds a loaded submodule on its package; where a public name is
        # also a submodule's name (``osmosis.evolve``, ``texture.transfer``), the name wins, as
        # it did when the package imported it eagerly.
        if (name in self._lazy_names and isinstance(value, types.ModuleType)
                and value.__name__ == f"{self.__name__}.{name}"):
            value = getattr(value, name)
        super().__setattr__(name, value)

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(self._lazy_names))


def lazy_package(package: str, exports: Mapping[str, Iterable[str]]) -> None:
    """Make the package ``package`` (its ``__name__``) load ``exports`` (relative submodule ->
    public names) on first access."""
    module = sys.modules[package]
    names = {name: sub for sub, group in exports.items() for name in group}
    object.__setattr__(module, "_lazy_names", names)
    module.__class__ = _LazyPackage

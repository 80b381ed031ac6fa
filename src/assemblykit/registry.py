"""Registries: find models, encodings, scenes and strategies by name.

A registry is a decorator that files a factory under a name (timm's ``_registry.py`` idea)
plus :meth:`Registry.list` with filters. Registration happens when the defining module is
imported; each registry knows which modules to import on a miss, so that looking up a name
never depends on import order and ``import assemblykit`` stays cheap (no torch, no numba).

Example
-------
>>> from assemblykit.registry import MODELS
>>> @MODELS.register("my-model", kind="classifier")
... def _make(**params):
...     return MyEstimator(**params)
>>> MODELS.create("my-model", k=3)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from assemblykit.errors import UnknownNameError


@dataclass(frozen=True)
class Entry:
    """A registered factory with its name and tags."""

    name: str
    factory: Callable[..., Any]
    tags: dict[str, Any] = field(default_factory=dict)
    doc: str = ""


class Registry:
    """Named factories of one kind.

    Parameters
    ----------
    kind : str
        What the registry holds ("model", "encoding", ...), used in error messages.
    modules : iterable of str
        Modules whose import registers this registry's entries. They are imported the
        first time a lookup misses or the registry is listed.
    """

    def __init__(self, kind: str, modules: Iterable[str] = ()):
        self.kind = kind
        self._modules = list(modules)
        self._entries: dict[str, Entry] = {}
        self._loaded = False

    def add_module(self, module: str) -> None:
        """Add a module to import when the registry is populated."""
        if module not in self._modules:
            self._modules.append(module)
            self._loaded = False

    def register(
        self, name: str, **tags: Any
    ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        """Decorator filing ``factory`` under ``name`` with free-form ``tags``."""

        def decorator(factory: Callable[..., Any]) -> Callable[..., Any]:
            if name in self._entries and self._entries[name].factory is not factory:
                raise ValueError(f"{self.kind} {name!r} is registered twice")
            doc = (factory.__doc__ or "").strip().splitlines()
            self._entries[name] = Entry(name, factory, dict(tags), doc[0] if doc else "")
            return factory

        return decorator

    def _load(self) -> None:
        if self._loaded:
            return
        for module in self._modules:
            importlib.import_module(module)
        self._loaded = True

    def get(self, name: str) -> Entry:
        """The entry registered under ``name``; :class:`UnknownNameError` if none."""
        if name not in self._entries:
            self._load()
        try:
            return self._entries[name]
        except KeyError:
            known = ", ".join(sorted(self._entries)) or "(none)"
            raise UnknownNameError(f"unknown {self.kind} {name!r}; known: {known}") from None

    def create(self, name: str, /, **params: Any) -> Any:
        """Call the factory registered under ``name`` with ``params``."""
        return self.get(name).factory(**params)

    def list(self, **filters: Any) -> list[str]:
        """Sorted names whose tags equal every ``filters`` item."""
        self._load()
        return sorted(
            n
            for n, e in self._entries.items()
            if all(e.tags.get(k) == v for k, v in filters.items())
        )

    def __contains__(self, name: str) -> bool:
        try:
            self.get(name)
        except UnknownNameError:
            return False
        return True


# One registry per kind of thing. Modules listed here register into them on first lookup;
# a new module appends itself with ``add_module`` only if it is outside these packages.
MODELS = Registry("model", ["assemblykit.models"])
ENCODINGS = Registry("encoding", ["assemblykit.encode"])
SCENES = Registry("scene", ["assemblykit.sim"])
STRATEGIES = Registry("strategy", ["assemblykit.control"])


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """Parse ``name`` or ``name:key=value,key=value`` into a name and typed parameters.

    Values are read as bool (``true``/``false``), int, float, ``none`` or left as strings.

    >>> parse_spec("knn-dtw:window=0.1,k=1")
    ('knn-dtw', {'window': 0.1, 'k': 1})
    """
    name, _, rest = spec.partition(":")
    name = name.strip()
    if not name:
        raise UnknownNameError(
            f"empty name in spec {spec!r}; expected 'name' or 'name:key=value,...'"
        )
    params: dict[str, Any] = {}
    if rest.strip():
        for item in rest.split(","):
            key, eq, value = item.partition("=")
            if not eq or not key.strip():
                raise ValueError(f"bad parameter {item!r} in spec {spec!r}; expected key=value")
            params[key.strip()] = _parse_value(value.strip())
    return name, params


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text

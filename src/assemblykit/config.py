"""Typed experiment configs that check themselves and round-trip through TOML.

A config is a dataclass deriving from :class:`Config`. ``__post_init__`` validates values;
:meth:`Config.to_dict` adds a ``type`` field (the class's ``config_type``) so a saved file
says what it configures; :meth:`Config.from_dict` refuses unknown keys and wrong types with
a :class:`~assemblykit.errors.ConfigError` naming the key (LeRobot's configuration style).
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from assemblykit._io import write_text
from assemblykit.errors import ConfigError

C = TypeVar("C", bound="Config")


@dataclasses.dataclass
class Config:
    """Base class of experiment configs."""

    config_type: ClassVar[str] = "config"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.config_type}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Config):
                v = v.to_dict()
            elif isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, Path):
                v = str(v)
            if v is not None:  # TOML has no null: absent means None
                out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> typing.Self:
        data = dict(data)
        kind = data.pop("type", cls.config_type)
        if kind != cls.config_type:
            raise ConfigError(
                f"config of type {kind!r} given where {cls.config_type!r} is expected"
            )
        hints = typing.get_type_hints(cls)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown key(s) {unknown}; known: {sorted(names)}")
        kwargs = {k: _coerce(cls.__name__, k, v, hints[k]) for k, v in data.items()}
        return cls(**kwargs)

    def to_toml(self, path: str | Path) -> Path:
        import tomli_w

        return write_text(path, tomli_w.dumps(self.to_dict()))

    @classmethod
    def from_toml(cls, path: str | Path) -> typing.Self:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such config file") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: not valid TOML ({exc})") from None
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None


def _coerce(owner: str, key: str, value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(owner, key, value, arg)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{owner}.{key}: bad value {value!r}")
    if isinstance(hint, type) and issubclass(hint, Config):
        if not isinstance(value, dict):
            raise ConfigError(f"{owner}.{key}: expected a table, got {value!r}")
        return hint.from_dict(value)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{owner}.{key}: expected a list, got {value!r}")
        inner = args[0] if args else Any
        items = [_coerce(owner, key, v, inner) for v in value]
        return tuple(items) if origin is tuple else items
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{owner}.{key}: expected a table, got {value!r}")
        return dict(value)
    if hint is Any:
        return value
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint is Path and isinstance(value, str):
        return Path(value)
    if isinstance(hint, type) and issubclass(hint, str) and isinstance(value, str):
        return hint(value)  # str enums
    if isinstance(hint, type) and not isinstance(value, hint):
        raise ConfigError(f"{owner}.{key}: expected {hint.__name__}, got {value!r}")
    if isinstance(hint, type) and hint is int and isinstance(value, bool):
        raise ConfigError(f"{owner}.{key}: expected int, got {value!r}")
    return value

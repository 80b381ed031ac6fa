import dataclasses
from typing import ClassVar

import pytest

from assemblykit.config import Config
from assemblykit.errors import ConfigError, UnknownNameError
from assemblykit.registry import Registry, parse_spec


def test_parse_spec_types_values():
    assert parse_spec("knn-dtw:window=0.1,k=1") == ("knn-dtw", {"window": 0.1, "k": 1})
    assert parse_spec("rp-cnn:head=l2svm,quick=true,x=none") == (
        "rp-cnn",
        {"head": "l2svm", "quick": True, "x": None},
    )
    assert parse_spec("lstm") == ("lstm", {})
    with pytest.raises(ValueError, match="key=value"):
        parse_spec("lstm:epochs")


def test_registry_register_create_list_and_unknown():
    reg = Registry("thing")

    @reg.register("a", kind="x")
    def make_a(**p):
        """Make an A."""
        return ("a", p)

    @reg.register("b", kind="y")
    def make_b(**p):
        return ("b", p)

    assert reg.create("a", k=2) == ("a", {"k": 2})
    assert reg.list() == ["a", "b"] and reg.list(kind="y") == ["b"]
    assert reg.get("a").doc == "Make an A."
    with pytest.raises(UnknownNameError, match="unknown thing 'c'; known: a, b"):
        reg.get("c")
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("a")(make_b)


@dataclasses.dataclass
class _Cfg(Config):
    config_type: ClassVar[str] = "unit"
    name: str
    size: float = 1.0
    items: list[str] = dataclasses.field(default_factory=list)
    limit: int | None = None


def test_config_toml_round_trip_and_errors(tmp_path):
    cfg = _Cfg(name="x", size=2, items=["a", "b"])
    path = cfg.to_toml(tmp_path / "c.toml")
    assert 'type = "unit"' in path.read_text()
    back = _Cfg.from_toml(path)
    assert back == _Cfg(name="x", size=2.0, items=["a", "b"]) and isinstance(back.size, float)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['colour'\]"):
        _Cfg.from_dict({"name": "x", "colour": 1})
    with pytest.raises(ConfigError, match="_Cfg.size: expected float"):
        _Cfg.from_dict({"name": "x", "size": "big"})
    with pytest.raises(ConfigError, match="type 'other'"):
        _Cfg.from_dict({"type": "other", "name": "x"})
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        _Cfg.from_toml(bad)

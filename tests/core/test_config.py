from __future__ import annotations

from dataclasses import dataclass, field

import importlib
import sys
import textwrap
import types

import draccus
import pytest
from draccus.choice_types import ChoiceType

from crosshand.core.config import load_config, parse_overrides, save_config
from crosshand.core.errors import ConfigError, RegistryError
from crosshand.core.registry import Registry, RegistryChoice


@dataclass
class Inner:
    dt: float = 1e-4
    res: int = 32


@dataclass
class Outer:
    inner: Inner = field(default_factory=Inner)
    name: str = "scene"


def test_overrides_parse_nested_values():
    assert parse_overrides(["a.b=3", "--c=x", "d=[1, 2]"]) == {"a": {"b": 3}, "c": "x", "d": [1, 2]}
    with pytest.raises(ConfigError):
        parse_overrides(["no_equals_sign"])


def test_yaml_then_overrides_then_roundtrip(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("inner:\n  res: 64\n")
    cfg = load_config(Outer, p, ["inner.dt=2e-4"])
    assert cfg.inner.res == 64 and cfg.inner.dt == pytest.approx(2e-4) and cfg.name == "scene"
    saved = save_config(cfg, tmp_path / "out" / "resolved.yaml")
    assert load_config(Outer, saved) == cfg


def test_typo_names_the_bad_key(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("inner:\n  rez: 64\n")
    with pytest.raises(ConfigError, match="rez"):
        load_config(Outer, p)
    with pytest.raises(ConfigError, match="dtt"):
        load_config(Outer, None, ["inner.dtt=1"])


def test_registry_unknown_key_lists_known_keys():
    reg: Registry[type] = Registry("widget")
    reg.register("alpha")(int)
    reg.register("beta")(float)
    assert reg.get("alpha") is int
    with pytest.raises(RegistryError, match="alpha, beta"):
        reg.get("gamma")
    with pytest.raises(RegistryError, match="already registered"):
        reg.register("alpha")(str)



@dataclass
class Shape(draccus.ChoiceRegistry):
    size: float = 1.0


@Shape.register_subclass("ball")
@dataclass
class Ball(Shape):
    pass


@dataclass
class Holder:
    shape: Shape = field(default_factory=Ball)


def test_choice_without_type_is_a_config_error():
    assert load_config(Holder, None, ["shape.type=ball", "shape.size=2"]).shape.size == 2
    with pytest.raises(ConfigError):
        load_config(Holder, None, ["shape.size=2"])
    with pytest.raises(ConfigError, match="cube"):
        load_config(Holder, None, ["shape.type=cube"])



WIDGET_GROUP = "crosshand.test_widgets"


@dataclass
class Widget(RegistryChoice, ChoiceType, registry=Registry("widget", entry_point_group=WIDGET_GROUP)):
    size: float = 1.0


@Widget.register("plain")
@dataclass
class Plain(Widget):
    pass


@dataclass
class WidgetBox:
    widget: Widget = field(default_factory=Plain)


def test_registry_choice_decodes_registered_and_plugin_types(tmp_path, monkeypatch):
    """The one idiom: a Registry behind draccus' choice protocol. Decoding asks the registry, so an
    entry-point plug-in (a dist-info on sys.path, what pip leaves) loads when a config names it:
    a module that registers itself, or `module:Class` registered under the entry point's name."""
    (tmp_path / "widget_plugin.py").write_text(textwrap.dedent("""
        from dataclasses import dataclass
        import test_config_widget_base as base

        @base.Widget.register("fancy")
        @dataclass
        class Fancy(base.Widget):
            shine: float = 2.0

        @dataclass
        class Loose(base.Widget):
            pass
        """))
    info = tmp_path / "widget_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: widget-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{WIDGET_GROUP}]\nfancy = widget_plugin\nloose = widget_plugin:Loose\n")
    base = types.ModuleType("test_config_widget_base")
    base.Widget = Widget
    monkeypatch.setitem(sys.modules, "test_config_widget_base", base)
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    assert load_config(WidgetBox, None, ["widget.type=plain"]).widget.key == "plain"
    fancy = load_config(WidgetBox, None, ["widget.type=fancy", "widget.shine=3"]).widget
    assert (fancy.key, fancy.shine) == ("fancy", 3.0)
    assert load_config(WidgetBox, None, ["widget.type=loose"]).widget.key == "loose"
    with pytest.raises(ConfigError, match=r"widget: unknown widget 'round'; known widgets: fancy, loose, plain"):
        load_config(WidgetBox, None, ["widget.type=round"])
    monkeypatch.delitem(sys.modules, "widget_plugin", raising=False)

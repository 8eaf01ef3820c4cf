"""services/registry.py: named plug-ins, loaded lazily, with errors that name the choices."""

import pytest

from services.registry import Registry


def test_load_and_choices():
    reg = Registry("thing", {"geo": "services.geometry:wrap_pi", "reg": "services.registry:Registry"})
    assert reg.names() == ["geo", "reg"] and reg.choices() == "geo | reg" and "geo" in reg and len(reg) == 2
    from services.geometry import wrap_pi

    assert reg.load("geo") is wrap_pi


def test_unknown_name_names_the_choices():
    reg = Registry("sensor.model", {"a": "services.geometry:wrap_pi"})
    with pytest.raises(ValueError, match=r"unknown sensor.model 'b': choose one of a"):
        reg.load("b")


def test_missing_module_is_a_value_error_but_a_broken_module_is_not_hidden():
    reg = Registry("controller", {"gone": "services.no_such_module:X"})
    with pytest.raises(ValueError, match="not available"):
        reg.load("gone")
    with pytest.raises(ValueError, match="not 'module:attribute'"):
        Registry("controller", {"bad": "services.geometry.wrap_pi"})

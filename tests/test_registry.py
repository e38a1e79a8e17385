"""The one registry lookup (:mod:`idcontrol.registry`) behind identify, make_controller, make_estimator and run.

Every registered name of the package resolves to the object its line names; an unknown
name and a broken line are refused where they are looked up, with the valid names or what
was expected in the message.
"""

import pytest

from idcontrol.control import CONTROLLERS, controller_class
from idcontrol.errors import ConfigError, UnknownNameError
from idcontrol.estimation import ESTIMATORS, estimator_class
from idcontrol.models import IDENTIFIERS
from idcontrol.registry import registered, registered_module
from idcontrol.scenarios import SCENARIOS, scenario_module

REGISTRIES = {"identifier": (IDENTIFIERS, "idcontrol.models"), "controller": (CONTROLLERS, "idcontrol.control"),
              "estimator": (ESTIMATORS, "idcontrol.estimation"), "scenario": (SCENARIOS, "idcontrol.scenarios")}


@pytest.mark.parametrize("kind", sorted(REGISTRIES))
def test_every_registered_name_resolves_to_what_its_line_names(kind):
    registry, package = REGISTRIES[kind]
    for name, (module, attribute, _) in registry.items():
        obj = registered(kind, name, registry, package)
        assert registered_module(kind, name, registry, package).__name__ == f"{package}.{module}"
        assert obj is getattr(registered_module(kind, name, registry, package), attribute)
        assert callable(obj)


def test_the_package_lookups_are_the_shared_one():
    assert controller_class("lqr") is registered("controller", "lqr", CONTROLLERS, "idcontrol.control")
    assert estimator_class("kf") is registered("estimator", "kf", ESTIMATORS, "idcontrol.estimation")
    assert scenario_module("cart") is registered_module("scenario", "cart", SCENARIOS, "idcontrol.scenarios")


@pytest.mark.parametrize("lookup", [controller_class, estimator_class, scenario_module])
def test_an_unknown_name_lists_the_valid_ones(lookup):
    with pytest.raises(UnknownNameError, match=r"unknown \w+ 'nope'; expected one of: ") as info:
        lookup("nope")
    registry = {controller_class: CONTROLLERS, estimator_class: ESTIMATORS, scenario_module: SCENARIOS}[lookup]
    assert all(name in str(info.value) for name in registry)


def test_a_broken_line_is_refused_with_what_was_expected():
    registry = {"no_attr": ("lqr", "NoSuchClass", "a line naming a missing class"),
                "no_tuple": "lqr"}
    with pytest.raises(ConfigError, match=r"controller 'no_attr': expected module 'idcontrol.control.lqr' to "
                                          r"define 'NoSuchClass'"):
        registered("controller", "no_attr", registry, "idcontrol.control")
    with pytest.raises(ConfigError, match=r"expected \(module, attribute, description\) strings, received 'lqr'"):
        registered("controller", "no_tuple", registry, "idcontrol.control")

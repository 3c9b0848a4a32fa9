"""Every numeric parameter of every controller is checked, and its message names it."""

from __future__ import annotations

import inspect
import math
import re

import pytest

from cdfbench.controllers import CONTROLLERS, HeadingLaw
from cdfbench.exceptions import ParameterError

ZERO_ALLOWED = {
    "eta",
    "goal_radius",
    "min_speed",
    "guard_gain",
    "theta_max",  # no rotation: the plain CLF-CBF-QP
    "k_rep",  # no repulsion
    "margin",  # the planner's polygons on the grown circles themselves
    "strength",  # the social force without repulsion: its driving force alone
    "step_time",  # the social force's circular interaction (no ellipse along the step)
}  # a radius or threshold may be 0: off
LOWER = {"kappa": 1}  # a navigation function's exponent is at least 1


def numeric_parameters(cls):
    """(name, default) of every keyword parameter with a number as default, the QP base's
    included (its ``**qp_options``)."""
    found = {}
    dropped = getattr(cls, "dropped_parameters", ())
    classes = [k for k in cls.__mro__ if "__init__" in vars(k) and k.__module__ != "builtins"]
    for klass in classes:
        if klass.__name__ == "Controller":
            continue
        for name, p in inspect.signature(klass.__init__).parameters.items():
            if name in dropped:
                continue
            default = p.default
            optional_number = default is None and str(p.annotation) == "float | None"
            if optional_number or (
                isinstance(default, int | float) and not isinstance(default, bool)
            ):
                found.setdefault(name, default)
    return found


def build(cls, **params):
    if cls is HeadingLaw:
        return HeadingLaw(CONTROLLERS["grad_rho"](), **params)
    return cls("piqp", **params) if cls.uses_qp else cls(**params)


CASES = [
    (cls.__name__ if cls is HeadingLaw else name, cls, param, default)
    for name, cls in [*CONTROLLERS.items(), ("heading", HeadingLaw)]
    for param, default in numeric_parameters(cls).items()
]


def test_every_controller_has_checked_parameters():
    names = {case[0] for case in CASES}
    assert names == set(CONTROLLERS) - {"nominal"} | {"HeadingLaw"}  # the nominal has none
    assert len(CASES) >= 50


def message(owner, param, value):
    """The whole message, anchored: the owner, the parameter, its range, the value given."""
    name = "heading" if owner == "HeadingLaw" else owner
    sign = ">=" if param in ZERO_ALLOWED or param in LOWER else ">"
    low = LOWER.get(param, 0)
    return (
        rf"^{re.escape(name)}: {param} must be a number {sign} {low}, got {re.escape(repr(value))}$"
    )


@pytest.mark.parametrize("owner,cls,param,default", CASES, ids=[f"{c[0]}.{c[2]}" for c in CASES])
@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, "fast", True])
def test_a_bad_value_names_the_parameter(owner, cls, param, default, bad):
    with pytest.raises(ParameterError, match=message(owner, param, bad)):
        build(cls, **{param: bad})
    build(cls, **{param: default})  # the default itself is accepted


@pytest.mark.parametrize("owner,cls,param,default", CASES, ids=[f"{c[0]}.{c[2]}" for c in CASES])
def test_zero_only_where_it_means_off(owner, cls, param, default):
    if param in ZERO_ALLOWED:
        build(cls, **{param: 0.0})
    elif param == "s_min":
        with pytest.raises(ParameterError, match="s_min must be a number > 0"):
            build(cls, s_min=0.0)
    else:
        with pytest.raises(ParameterError, match=message(owner, param, 0.0)):
            build(cls, **{param: 0.0})


def test_the_other_checks_name_their_parameter():
    qp_cdf = CONTROLLERS["qp_cdf"]
    with pytest.raises(ParameterError, match=r"qp_cdf: s_min must be < beta \(0.001\), got 0.01"):
        qp_cdf("piqp", s_min=0.01)
    with pytest.raises(ParameterError, match="qp_cdf: nominal must be 'none', 'lqr' or a callable"):
        qp_cdf("piqp", nominal="pid")
    for name in ("qp_cdf", "clf_cbf_qp", "cbf_qp_native"):
        with pytest.raises(ParameterError, match=f"{name}: fallback must be one of"):
            CONTROLLERS[name]("piqp", fallback="brake")
    with pytest.raises(TypeError, match="alpah"):  # a misspelt name: Python's own message
        qp_cdf("piqp", alpah=3)


def test_parameters_without_a_numeric_default_are_checked_too():
    from cdfbench import duffing_scenario

    with pytest.raises(ParameterError, match=r"^grad_rho: u_bound must be a number > 0, got -2.0$"):
        CONTROLLERS["grad_rho"](u_bound=-2.0)
    for name in ("weight_a", "weight_omega"):
        with pytest.raises(ParameterError, match=rf"^cbf_qp_native: {name} must be a number > 0"):
            CONTROLLERS["cbf_qp_native"]("piqp", **{name: 0.0})
    scenario = duffing_scenario()
    for name in ("qp_cdf", "clf_cbf_qp"):
        with pytest.raises(ParameterError, match=rf"^{name}: u_min must be <= u_max"):
            CONTROLLERS[name]("piqp", u_min=3.0, u_max=-3.0).reset(scenario)
        with pytest.raises(ParameterError, match=rf"^{name}: u_min and u_max must be finite"):
            CONTROLLERS[name]("piqp", u_min=math.nan).reset(scenario)

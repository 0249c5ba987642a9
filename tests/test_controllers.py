"""The controller registry (:mod:`ipcontrol.controllers`), the simulation handed a
controller object or factory, the summary's ``models`` and re-running a trial from its
written ``config.toml``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

import ipcontrol
from ipcontrol import controllers as C
from ipcontrol.errors import InvalidChoice, InvalidValue, IPControlError
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments import read_config, run_trial, save_trial
from ipcontrol.options import InvalidOption, OptionGroup, describe, option, to_dict
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.pd import JointPDController, PDOptions
from ipcontrol.sim import TrialConfig, controller_context, simulate

SHORT = TrialConfig(task="stand", duration_s=0.05, seed=3)


def test_builtin_names_descriptions_and_options() -> None:
    assert C.controller_names()[:4] == ("pd", "base", "mixing", "rhc")
    for name in ("pd", "base", "mixing", "rhc"):
        assert C.controller_description(name)
        assert isinstance(C.controller_options(name), type)
    assert C.controller_options("pd") is PDOptions
    assert C.controller_builds_models("rhc") and not C.controller_builds_models("pd")
    keys = {info.key: info for info in describe(PDOptions)}
    assert set(keys) == {"kp_per_limit", "damping_ratio", "gravity_compensation", "reference"}
    assert keys["kp_per_limit"].unit == "1/rad" and keys["kp_per_limit"].doc
    assert "initial, stance" in keys["reference"].valid


def test_unknown_controller_lists_the_valid_names() -> None:
    with pytest.raises(InvalidChoice, match="pd, base, mixing, rhc"):
        C.controller_options("lqr")
    with pytest.raises(InvalidChoice, match="pd, base, mixing, rhc"):
        run_trial(SHORT.replace(controller="lqr"))


@pytest.mark.parametrize(
    ("options", "key", "fragment"),
    [
        ({"kp": 1.0}, "kp", "valid keys here: kp_per_limit, damping_ratio, gravity_compensation, reference"),
        ({"kp_per_limit": -1.0}, "kp_per_limit", ">= 0"),
        ({"reference": "zero"}, "reference", "initial, stance"),
        ({"gravity_compensation": 1}, "gravity_compensation", "true or false"),
    ],
)
def test_make_controller_names_the_bad_key(options: dict[str, Any], key: str, fragment: str) -> None:
    context = controller_context(SHORT.replace(controller_options=options))
    with pytest.raises(InvalidOption, match=fragment) as err:
        C.make_controller("pd", context)
    assert err.value.key == key
    with pytest.raises(InvalidOption, match=key):
        run_trial(SHORT.replace(controller_options=options))


def test_make_controller_hands_the_resolved_options_on_the_context() -> None:
    context = controller_context(SHORT.replace(controller_options={"kp_per_limit": 3}))
    assert context.options is None
    pd = C.make_controller("pd", context)
    assert isinstance(pd, JointPDController)
    assert pd.options == PDOptions(kp_per_limit=3.0)
    np.testing.assert_array_equal(pd.kp, 3.0 * context.world.torque_limits)


def test_every_builtin_controller_resolves_option_groups() -> None:
    """Every built-in controller's options are an OptionGroup; a bad key raises naming
    it; what a trial records is the resolved options' plain data."""
    for name in C.controller_names():
        opts = C.resolve_options(name, {})
        assert isinstance(opts, C.controller_options(name)) and isinstance(opts, OptionGroup)
        with pytest.raises(IPControlError, match="no_such_key"):
            C.resolve_options(name, {"no_such_key": 1})
        assert C.options_data(opts) == to_dict(opts)


@dataclass(frozen=True)
class _HoldOptions(OptionGroup):
    scale: float = option(1.0, "stiffness scale of the wrapped PD servo", gt=0)


class _Hold:
    """A user's controller: the PD servo at a scaled stiffness, with a provenance."""

    name = "hold"
    seen: ClassVar[list[ControllerContext]] = []

    def __init__(self, context: ControllerContext) -> None:
        _Hold.seen.append(context)
        self.pd = JointPDController(context.world, PDOptions(kp_per_limit=2.0 * context.options.scale))

    def compute(self, state: EstimatedState) -> np.ndarray:
        return self.pd.compute(state)

    def internals(self) -> dict[str, float]:
        return self.pd.internals()

    def model_provenance(self) -> list[dict[str, Any]]:
        return [{"level": 1, "name": "hold", "kind": "linear", "fingerprint": "f", "loop_fingerprint": "g"}]


def test_a_registered_controller_runs_by_name() -> None:
    C.register_controller("hold", _Hold, options=_HoldOptions, description="test controller", builds_models=True)
    try:
        assert "hold" in ipcontrol.controller_names()
        with pytest.raises(InvalidValue, match="already registered"):
            C.register_controller("hold", _Hold, options=_HoldOptions, description="again")
        _Hold.seen.clear()
        config = SHORT.replace(controller="hold", mass_error=0.2, controller_options={"scale": 1})
        result = ipcontrol.run_trial(config)
        (context,) = _Hold.seen
        assert context.options == _HoldOptions(scale=1.0)
        assert context.model_errors.mass_error == 0.2
        # it builds models: with scope "models" its running world is exact, its model world is not
        plant_mass = controller_context(config).model_world.model.body_mass
        np.testing.assert_array_equal(context.model_world.model.body_mass, plant_mass)
        assert not np.array_equal(context.world.model.body_mass, plant_mass)
        assert result.config.controller_options == {"scale": 1.0}
        assert result.summary["models"] == _Hold(context).model_provenance()
        # the same trace as the PD servo it wraps (same stiffness, exact masses)
        exact = config.replace(mass_error=0.0)
        pd = run_trial(exact.replace(controller="pd", controller_options={}))
        assert run_trial(exact).trace.equals(pd.trace)
        assert pd.summary["models"] == []
    finally:
        C.unregister_controller("hold")
    assert "hold" not in C.controller_names()
    with pytest.raises(InvalidValue, match="without spaces"):
        C.register_controller("my hold", _Hold, options=None, description="x")
    with pytest.raises(InvalidValue, match="OptionGroup"):
        C.register_controller("hold", _Hold, options=dict, description="x")  # type: ignore[arg-type]


def test_simulate_takes_a_controller_object_or_a_factory() -> None:
    by_name = run_trial(SHORT)
    factory = simulate(SHORT, JointPDController.from_context)
    context = controller_context(SHORT)
    obj = simulate(SHORT, JointPDController(context.world))
    via_api = ipcontrol.run_trial(SHORT, controller=JointPDController.from_context)
    for other in (factory, obj, via_api):
        assert by_name.trace.equals(other.trace)
    with pytest.raises(InvalidValue, match="controller object"):
        simulate(SHORT, 42)  # type: ignore[arg-type]
    with pytest.raises(InvalidValue, match="not a controller"):
        simulate(SHORT, lambda context: None)  # type: ignore[arg-type, return-value]


def test_a_trial_reruns_exactly_from_its_config_toml(tmp_path: Path) -> None:
    config = SHORT.replace(controller_options={"kp_per_limit": 2.5}, mass_error=0.1)
    first = run_trial(config)
    assert first.config.controller_options == to_dict(PDOptions(kp_per_limit=2.5))
    save_trial(first, tmp_path / "a", plots=False)
    again = read_config(tmp_path / "a" / "config.toml")
    assert again == first.config
    second = run_trial(again)
    assert second.trace.equals(first.trace)
    assert second.config == first.config

"""Feature sets declared with their task (models/features.py)."""

from __future__ import annotations

import pytest

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models import features as F
from ipcontrol.models.features import (
    FEATURE_SETS,
    feature_choices,
    feature_set,
    feature_sets,
    register_feature_set,
    resolve_features,
)
from ipcontrol.world.world import World


@pytest.fixture(scope="module")
def worlds() -> dict[str, World]:
    return {t: World.load(t, "ideal") for t in ("stand", "seesaw", "bongo")}


def test_bongo_sets_belong_to_bongo_and_generic_sets_to_every_world(worlds: dict[str, World]) -> None:
    for name in ("fixed_body", "free_body", "two_link"):
        assert feature_set(name).task == "bongo"
    assert feature_set("lateral_com").task is None
    assert set(feature_sets(worlds["bongo"])) >= {"fixed_body", "free_body", "two_link", "lateral_com", "com"}
    for task in ("stand", "seesaw"):
        assert set(feature_sets(worlds[task])) == {"lateral_com", "com"}
        feats = resolve_features(worlds[task], ["lateral_com"])
        assert tuple(f.name for f in feats) == ("com.x", "com.x_rate")
    assert FEATURE_SETS["fixed_body"] == ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate")


def test_a_set_of_another_task_is_an_error_listing_the_valid_sets(worlds: dict[str, World]) -> None:
    with pytest.raises(InvalidChoice, match="the bongo task's feature set") as err:
        resolve_features(worlds["stand"], ["fixed_body"])
    assert "lateral_com" in err.value.choices and "fixed_body" not in err.value.choices
    assert err.value.choices == feature_choices(worlds["stand"])
    with pytest.raises(InvalidChoice, match="no_such"):
        resolve_features(worlds["stand"], ["no_such"])
    with pytest.raises(InvalidChoice, match="feature set"):
        feature_set("no_such")


def test_register_a_task_set_and_a_generic_set(worlds: dict[str, World], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(F, "_SETS", dict(F._SETS))
    monkeypatch.setattr(F, "FEATURE_SETS", dict(F.FEATURE_SETS))
    fs = register_feature_set("board_only", ("board.angle", "board.angle_rate"), task="seesaw", description="tilt")
    assert fs.task == "seesaw" and F.FEATURE_SETS["board_only"] == ("board.angle", "board.angle_rate")
    assert "board_only" in feature_sets(worlds["seesaw"])
    assert "board_only" not in feature_sets(worlds["bongo"])  # declared for the seesaw
    assert register_feature_set("board_only", ("board.angle", "board.angle_rate"), task="seesaw") is fs
    register_feature_set("torso", ("torso.inclination", "torso.inclination_rate"))
    for w in worlds.values():
        assert [f.name for f in resolve_features(w, ["torso"])] == ["torso.inclination", "torso.inclination_rate"]
    # a set whose features the world lacks is not valid there
    register_feature_set("roller_only", ("roller.x", "roller.x_rate"))
    assert "roller_only" in feature_sets(worlds["bongo"]) and "roller_only" not in feature_sets(worlds["seesaw"])


@pytest.mark.parametrize(
    ("name", "features", "task", "match"),
    [
        ("", ("com.x",), None, "non-empty"),
        ("com.x", ("com.x",), None, "without dots"),
        ("empty", (), None, "at least one"),
        ("twice", ("com.x", "com.x"), None, "twice"),
        ("moon", ("com.x",), "moon", "task"),
        ("fixed_body", ("com.x",), "bongo", "already declared"),
    ],
)
def test_bad_declarations_raise(name: str, features: tuple[str, ...], task: str | None, match: str) -> None:
    with pytest.raises((InvalidValue, InvalidChoice), match=match):
        register_feature_set(name, features, task=task)

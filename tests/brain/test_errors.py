"""Bad input to the brain's public API raises the project's typed errors (protocols.errors), and
the core stays free of the robot stack."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from brain import HillClimber, IMRLAgent, Option, OptionModel, SkillKB
from brain.aibo.experiments import ExperimentError, run_experiment
from brain.aibo.plots import PlotError, make_plots
from brain.aibo.skills import Explore, Ticker
from brain.aibo.sweep import run_seeds
from brain.core.errors import BadDocument
from brain.core.models import decode_state, encode_state, exact_option_model
from brain.playroom2004 import PlayroomEnv
from protocols.errors import (
    AiboError,
    BadArgument,
    PersistentError,
    UnknownName,
    WrongState,
    WrongType,
)


def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def test_imrl_agent_bad_construction() -> None:
    with pytest.raises(WrongType, match="Generator"):
        IMRLAgent([0, 1], 42)  # type: ignore[arg-type]
    with pytest.raises(WrongType, match="IMRLParams"):
        IMRLAgent([0, 1], rng(), {"gamma": 0.5})  # type: ignore[arg-type]
    with pytest.raises(BadArgument, match="at least one"):
        IMRLAgent([], rng())
    with pytest.raises(BadArgument, match="actions"):
        IMRLAgent([0, 1], rng(), skills=SkillKB([1, 0], 0.9))
    with pytest.raises(BadArgument, match="gamma"):
        IMRLAgent([0, 1], rng(), skills=SkillKB([0, 1], 0.5))


def test_skill_kb_unknown_names() -> None:
    kb = SkillKB(["a", "b"], 0.9, options=[Option("light", initiation=())])
    with pytest.raises(UnknownName, match="no option named 'music'") as err:
        kb["music"]
    assert isinstance(err.value, KeyError)  # old `except KeyError` sites still catch it
    assert "light" in str(err.value)  # the message names the options there are
    with pytest.raises(BadArgument, match=r"unknown primitive action 'c'; the actions are"):
        kb.action_index("c")


def test_option_model_bad_input() -> None:
    model = OptionModel()
    with pytest.raises(BadDocument, match="malformed option model"):
        OptionModel.from_json({"reward": []})
    model.reward[("s", float("nan"))] = 1.0
    with pytest.raises(WrongType, match="not finite"):
        model.to_json()
    with pytest.raises(WrongType, match="cannot encode"):
        encode_state(object())  # type: ignore[arg-type]
    with pytest.raises(BadDocument, match="not an encoded state"):
        decode_state({"a": 1})
    with pytest.raises(UnknownName, match="no outcomes"):
        exact_option_model({"s": {"a": [(1.0, "t", 0.0)]}}, lambda s: "b", lambda s: 0.0, 0.9)


def test_hill_climber_needs_a_generator() -> None:
    with pytest.raises(WrongType, match="Generator"):
        HillClimber(0.5, 0.1, lower=0.0, upper=1.0, rng=0)  # type: ignore[arg-type]


@pytest.mark.parametrize("kwargs, match", [
    ({"experiment": "4"}, "runs '1', '2' or '3'"),
    ({"experiment": "lighting"}, "runs '1', '2' or '3'"),
    ({"minutes": 0}, "minutes"),
    ({"minutes": "5"}, "minutes"),
    ({"minutes": float("nan")}, "minutes"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"seed": "7"}, "seed"),
    ({"light": "dusk"}, "light"),
])
def test_run_experiment_bad_arguments(tmp_path: Path, kwargs: dict[str, object],
                                      match: str) -> None:
    args = {"experiment": "1", "out": tmp_path, "seed": 0, "minutes": 0.01, **kwargs}
    with pytest.raises(ExperimentError, match=match) as err:
        run_experiment(**args)  # type: ignore[arg-type]
    assert isinstance(err.value, BadArgument) and isinstance(err.value, ValueError)
    assert not any(tmp_path.iterdir())  # refused before anything ran or was written


def test_run_seeds_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ExperimentError, match="unknown experiment"):
        run_seeds("x", tmp_path, seeds=[0])
    with pytest.raises(ExperimentError, match="no seeds"):
        run_seeds("1", tmp_path, seeds=[])
    with pytest.raises(ExperimentError, match="seed"):
        run_seeds("1", tmp_path, seeds=[0, -3])
    with pytest.raises(ExperimentError, match="minutes"):
        run_seeds("1", tmp_path, seeds=[0], minutes=-1.0)


def test_plot_error_is_in_the_hierarchy(tmp_path: Path) -> None:
    with pytest.raises(PlotError, match="not a directory"):
        make_plots(tmp_path / "missing")
    (tmp_path / "results.json").write_text("{", encoding="utf-8")
    with pytest.raises(PlotError, match="cannot read"):
        make_plots(tmp_path)


def test_playroom_env_step_before_reset() -> None:
    env = PlayroomEnv()
    with pytest.raises(WrongState, match="reset"):
        env.step(0)  # used to be a bare KeyError from the empty room
    env.reset(seed=0)
    assert env.step(0)[1] == 0.0


def test_skills_bad_arguments() -> None:
    with pytest.raises(BadArgument, match="turn_rate"):
        Explore(turn_rate=0.0)
    with pytest.raises(BadArgument, match="confirm"):
        Explore(confirm=0)

    class Robot:  # never used: the period is checked first
        lockstep = True

    with pytest.raises(BadArgument, match="control period"):
        Ticker(Robot(), period=0.0)  # type: ignore[arg-type]


def test_every_brain_error_is_a_persistent_bad_argument() -> None:
    for cls in (BadDocument, ExperimentError, PlotError):
        assert issubclass(cls, BadArgument) and issubclass(cls, ValueError)
        assert issubclass(cls, PersistentError) and issubclass(cls, AiboError)


def test_core_imports_nothing_of_the_robot_stack() -> None:
    code = (
        "import sys, json, brain, brain.core.options, brain.core.imrl, brain.core.models, "
        "brain.core.hillclimb, brain.core.errors; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('aibo_driver', 'emulator', 'protocols', 'aibo_cli', 'brain'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    loaded = json.loads(out)
    assert [m for m in loaded if not m.startswith("brain.core") and m != "brain"] == [
        "protocols", "protocols.errors"]

"""The 2004 playroom: Gymnasium conformance, its dynamics, and IMRL learning in it."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

from brain.core.imrl import IMRLAgent
from brain.core.options import SkillKB
from brain.playroom2004.env import (
    ACTIONS,
    BALL,
    BELL,
    BLUE,
    EVENTS,
    EYE_TO_RANDOM,
    GRAY_BLOCK,
    HAND_TO_EYE,
    INTERACT,
    MARKER_TO_EYE,
    N_OBSERVATIONS,
    PLAYROOM_PARAMS,
    RED,
    SEEN,
    SWITCH,
    PlayroomEnv,
    PlayroomObs,
    decode,
    encode,
)
from protocols.errors import BadArgument, WrongType


def test_gymnasium_env_checker_passes():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*spec.*")  # only gymnasium.make gives one
        check_env(PlayroomEnv(render_mode="ansi"), skip_render_check=False)


class Script:
    """Drive the playroom through its public actions, recording events and rewards."""

    def __init__(self, **kwargs) -> None:
        self.env = PlayroomEnv(**kwargs)
        self.obs = decode(self.env.reset(seed=3)[0])
        self.events: list[str] = []
        self.reward = 0.0
        self.terminated = False

    def do(self, action: int) -> frozenset[str]:
        code, reward, self.terminated, _, info = self.env.step(action)
        self.obs = decode(code)
        self.reward += reward
        self.events += sorted(info["events"])
        return info["events"]

    def look_at(self, seen: int) -> None:
        for _ in range(500):
            if self.obs.eye == seen:
                return
            self.do(EYE_TO_RANDOM)
        raise AssertionError(f"never saw {SEEN[seen]}")

    def use(self, seen: int) -> frozenset[str]:
        self.look_at(seen)
        self.do(HAND_TO_EYE)
        return self.do(INTERACT)


def test_the_monkey_cries_only_for_the_bell_in_the_dark_with_music():
    run = Script(terminate_on_monkey=True)
    assert not run.obs.light and not run.obs.music
    assert run.use(SWITCH) == {"light_on"} and run.obs.light
    assert run.do(INTERACT) == {"light_off"} and not run.obs.light
    assert run.use(GRAY_BLOCK) == frozenset() and not run.obs.music  # blocks need light
    run.use(SWITCH)
    assert run.use(BLUE) == {"music_on"} and run.obs.music
    assert run.do(INTERACT) == frozenset()  # already playing
    run.look_at(BELL)
    run.do(MARKER_TO_EYE)
    assert run.use(BALL) == {"bell"} and run.obs.bell and not run.obs.monkey  # light is on
    assert run.reward == 0.0 and not run.terminated
    run.use(SWITCH)
    assert run.use(BALL) == {"bell", "monkey"}
    assert run.obs.monkey and run.reward == 1.0 and run.terminated
    assert run.events == ["light_on", "light_off", "light_on", "music_on", "bell",
                          "light_off", "bell", "monkey"]


def test_red_block_turns_music_off_and_sounds_last_one_step():
    run = Script()
    run.use(SWITCH)
    run.use(BLUE)
    assert run.use(RED) == {"music_off"} and not run.obs.music
    run.look_at(BELL)
    run.do(MARKER_TO_EYE)
    run.use(BALL)
    assert run.obs.bell
    run.do(EYE_TO_RANDOM)
    assert not run.obs.bell


def test_kicking_the_ball_at_its_own_cell_does_nothing():
    run = Script()
    run.look_at(BALL)
    run.do(MARKER_TO_EYE)
    before = run.env.object_cells
    assert run.use(BALL) == frozenset() and run.env.object_cells == before


def test_layout_is_fixed_unless_asked_and_resets_are_seeded():
    env = PlayroomEnv(layout=7)
    env.reset(seed=1)
    cells = env.object_cells
    assert set(cells) == {"switch", "blue_block", "red_block", "ball", "bell", "monkey"}
    assert len(set(cells.values())) == 6
    env.reset(seed=2)
    assert env.object_cells == cells
    moving = PlayroomEnv(layout=None)
    layouts = set()
    for seed in range(5):
        moving.reset(seed=seed)
        layouts.add(tuple(sorted(moving.object_cells.items())))
    assert len(layouts) > 1

    def trajectory(seed):
        env = PlayroomEnv()
        out = [env.reset(seed=seed)[0]]
        rng = np.random.default_rng(0)
        out += [env.step(int(rng.integers(len(ACTIONS))))[0] for _ in range(300)]
        return out

    assert trajectory(4) == trajectory(4)


def test_truncation_and_bad_input():
    env = PlayroomEnv(max_steps=3)
    env.reset(seed=0)
    assert [env.step(0)[3] for _ in range(3)] == [False, False, True]
    with pytest.raises(BadArgument, match="invalid"):
        env.step(len(ACTIONS))
    with pytest.raises(WrongType, match="ints"):
        env.step(1.5)
    assert env.step(np.int64(2))[1] == 0.0  # numpy ints are fine
    with pytest.raises(BadArgument, match="size"):
        PlayroomEnv(size=2)
    with pytest.raises(BadArgument, match="max_steps"):
        PlayroomEnv(max_steps=0)
    with pytest.raises(BadArgument, match="render_mode"):
        PlayroomEnv(render_mode="human")
    with pytest.raises(BadArgument, match="observation"):
        decode(N_OBSERVATIONS)


@given(st.integers(0, len(SEEN) - 1), st.integers(0, len(SEEN) - 1),
       st.integers(0, len(SEEN) - 1), st.booleans(), st.booleans(), st.booleans(),
       st.booleans())
def test_observation_codec_round_trips(eye, hand, marker, light, music, bell, monkey):
    obs = PlayroomObs(eye, hand, marker, light, music, bell, monkey)
    code = encode(obs)
    assert 0 <= code < N_OBSERVATIONS and decode(code) == obs


# -- IMRL in the playroom ----------------------------------------------------------------------

SEEDS = (0, 1, 2)
PLAY_STEPS = 40_000
TASK_STEPS = 15_000


def play(seed, layout, steps, params, skills=None, extrinsic=False):
    """Run one agent; returns it and the steps at which the monkey cried."""
    env = PlayroomEnv(layout=layout)
    s, _ = env.reset(seed=seed)
    agent = IMRLAgent(range(len(ACTIONS)), np.random.default_rng(seed), params, skills)
    a = agent.start(s)
    cries = []
    for t in range(steps):
        s, r, _, _, info = env.step(a)
        if r > 0.0:
            cries.append(t)
        a = agent.step(r if extrinsic else 0.0, s, info["events"])
    return agent, cries


@pytest.fixture(scope="module")
def played() -> dict[int, IMRLAgent]:
    """Intrinsically motivated play, no extrinsic reward: one room per seed."""
    return {seed: play(seed, seed, PLAY_STEPS, PLAYROOM_PARAMS)[0] for seed in SEEDS}


def test_imrl_learns_simple_events_before_compound_ones(played):
    """Steps until each event has happened 10 times: light and music settle before bell/monkey."""
    tenth = {e: [] for e in EVENTS}
    for agent in played.values():
        assert [o.name for o in agent.options] and {o.name for o in agent.options} == set(EVENTS)
        for e in EVENTS:
            steps = [r.step for r in agent.events(e)]
            assert len(steps) >= 10, f"{e} was not practised in seed with {len(steps)} hits"
            tenth[e].append(steps[9])
    t = {e: float(np.median(v)) for e, v in tenth.items()}
    simple = ("light_on", "light_off", "music_on", "music_off")
    assert max(t["light_on"], t["light_off"]) < min(t["music_on"], t["music_off"])
    assert max(t[e] for e in simple) < t["monkey"]
    assert max(t["light_on"], t["light_off"]) < t["bell"] <= t["monkey"]
    # The rewards of the simplest event are spent first: boredom moves the agent on.
    first_bored = {e: next(r.step for r in played[0].events(e) if r.intrinsic_reward < 0.1)
                   for e in ("light_on", "monkey")}
    assert first_bored["light_on"] < first_bored["monkey"]


def test_options_from_play_make_the_monkey_cry_sooner_than_flat_q_learning(played):
    task = dataclasses.replace(PLAYROOM_PARAMS, intrinsic=False, q_init=0.0)
    first = {"options": [], "flat": []}
    count = {"options": [], "flat": []}
    for seed, agent in played.items():
        skills = SkillKB.from_json(json.loads(json.dumps(agent.skills.to_json())))
        for name, kb in (("options", skills), ("flat", None)):
            _, cries = play(100 + seed, seed, TASK_STEPS, task, skills=kb, extrinsic=True)
            first[name].append(cries[0] if cries else TASK_STEPS)
            count[name].append(len(cries))
    assert np.median(first["options"]) < 0.75 * np.median(first["flat"]), first
    assert np.median(count["options"]) > 10 * max(1.0, np.median(count["flat"])), count

"""The IMRL agent (paper Fig. 2): events, intrinsic reward, option growth, updates, execution."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from brain.core.imrl import IMRLAgent, IMRLParams, OptionCreated, SalientEvent
from brain.core.options import Option, SkillKB
from protocols.errors import BadArgument, WrongState, WrongType

GAMMA = 0.9


def agent_for(actions, seed=0, skills=None, **params) -> IMRLAgent:
    return IMRLAgent(actions, np.random.default_rng(seed), IMRLParams(**params), skills=skills)


def two_state_run(q: float, steps: int, seed: int = 0, **params) -> IMRLAgent:
    """s0 --go--> s1 with probability q (salient event "hit"), else stay; s1 --go--> s0."""
    agent = agent_for(["go"], seed, **params)
    rng = np.random.default_rng(seed + 100)
    s = "s0"
    agent.start(s)
    for _ in range(steps):
        if s == "s0" and rng.random() < q:
            s, events = "s1", {"hit"}
        else:
            s, events = "s0", set()
        agent.step(0.0, s, events)
    return agent


# -- salient events and intrinsic reward -------------------------------------------------------


def test_first_occurrence_creates_an_option_and_logs_it():
    agent = agent_for(["a", "b"])
    heard = []
    agent.add_listener(heard.append)
    agent.start("x")
    agent.step(0.0, "y", frozenset({"ping"}), time=12.5)
    assert [o.name for o in agent.options] == ["ping"]
    ping = agent.skills["ping"]
    assert ping.initiation == {"x"} and ping.termination == {"y"} and ping.event == "ping"
    assert ping.terminal_value == IMRLParams().terminal_value
    created, event = agent.log
    assert isinstance(created, OptionCreated) and created.option == "ping" and created.step == 1
    assert isinstance(event, SalientEvent)
    assert (event.event, event.intrinsic_reward, event.prediction) == ("ping", 1.0, 0.0)
    assert (event.state, event.next_state, event.time, event.option) == ("x", "y", 12.5, "ping")
    assert heard == agent.log
    agent.step(0.0, "z")
    agent.step(0.0, "y", {"ping"})
    assert len(agent.options) == 1 and len(agent.events("ping")) == 2
    assert ping.initiation == {"x", "z"}  # z led into the termination state y


def test_intrinsic_reward_is_computed_from_the_model_before_its_update():
    agent = agent_for(["go"], tau=2.0, alpha_model=0.5)
    agent.start("s0")
    rewards, before = [], []
    for _ in range(12):
        model = agent.skills["hit"].model if "hit" in agent.skills else None
        before.append(model.p("s1", "s0") if model else 0.0)
        agent.step(0.0, "s1", {"hit"})
        rewards.append(agent.last_intrinsic_reward)
        agent.step(0.0, "s0")
    logged = agent.events("hit")
    assert [e.prediction for e in logged] == before
    assert rewards == pytest.approx([2.0 * (1.0 - p) for p in before])
    assert rewards[0] == 2.0
    # Boredom: the prediction improves, so the reward falls, strictly once the model learns.
    assert all(b <= a for a, b in itertools.pairwise(rewards))
    assert rewards[-1] < 0.5


@pytest.mark.parametrize(("mode", "model_sees", "table_sees", "q_sees"), [
    ("extrinsic", False, False, False), ("model", False, True, False),
    ("total", True, False, True)])
def test_option_reward_picks_what_the_models_and_option_values_learn_from(
        mode, model_sees, table_sees, q_sees):
    # s0 -go-> s1 is the event "hit", with no extrinsic reward. The first time creates the
    # option; the second, now consistent with it, teaches its model and Q^o (alpha 1: exactly).
    agent = agent_for(["go"], option_reward=mode, alpha=1.0, alpha_model=1.0, gamma=0.5)
    agent.start("s0")
    agent.step(0.0, "s1", {"hit"})
    agent.start("s0")
    agent.step(0.0, "s1", {"hit"})  # consistent with the option now: its model learns
    o = agent.skills["hit"]
    r_int = agent.last_intrinsic_reward
    assert r_int > 0.0
    assert o.model.r("s0") == pytest.approx(r_int if model_sees else 0.0)
    assert o.model.r_intrinsic("s0") == pytest.approx(r_int if table_sees else 0.0)
    # Q^o(s0, go): the reward (with r_i or not) plus gamma times the terminal value 1.
    assert o.q["s0"][0] == pytest.approx((r_int if q_sees else 0.0) + 0.5 * 1.0)


@pytest.mark.parametrize("intrinsic", [True, False])
def test_the_behaviour_plans_with_the_intrinsic_table_only_while_it_has_intrinsic_reward(
        intrinsic):
    # A preloaded option (experiment 3 loads experiment 2's) whose model learned intrinsic
    # reward: an agent without intrinsic reward must not value the option by it.
    kb = SkillKB(["go"], 0.5)
    o = Option("hit", initiation=["s0"], termination=["s1"], event="hit")
    o.model.reward["s0"], o.model.intrinsic["s0"] = 0.25, 0.5
    kb.add(o)
    agent = agent_for(["go"], skills=kb, option_reward="model", intrinsic=intrinsic,
                      learn_options=False, alpha=1.0, gamma=0.5)  # the model stays as set
    agent.start("s0")
    agent.step(0.0, "s2")
    assert agent.q_values("s0")[o] == pytest.approx(0.25 + (0.5 if intrinsic else 0.0))


def test_option_values_back_up_through_other_options_without_their_intrinsic_reward():
    # o1's Q^o for calling o2 is o2's R^o plus what follows; o2's intrinsic table is the
    # behaviour's alone (else o1 would chase o2's salient event: D3).
    kb = SkillKB(["a"], 0.5)
    o1 = Option("o1", initiation=["s"], termination=["g"])
    o2 = Option("o2", initiation=["s"], termination=["t"])
    kb.add(o1)
    kb.add(o2)
    o2.model.reward["s"], o2.model.intrinsic["s"] = 0.25, 0.5
    kb.update_option_values("s", 0, 0.0, "x", alpha=1.0)
    assert o1.q["s"][2] == pytest.approx(0.25)  # no transition learned yet: R^o2 alone
    assert o2.model.backup("s", lambda x: 0.0, intrinsic=True) == pytest.approx(0.75)


@pytest.mark.parametrize(
    ("q", "normalise", "expected"),
    [
        (1.0, False, 1 - GAMMA),  # tau (1 - gamma) = 0.1
        (0.75, False, 1 - GAMMA * 0.75 / (1 - GAMMA * 0.25)),  # 0.129
        (1.0, True, 0.0),
        (0.75, True, 1 - 0.75 / (1 - GAMMA * 0.25)),
    ],
)
def test_reward_floor_of_pitfall6(q, normalise, expected):
    agent = two_state_run(q, 12_000, alpha_model=0.05, normalise_prediction=normalise)
    late = [e.intrinsic_reward for e in agent.events("hit")][-1500:]
    assert np.mean(late) == pytest.approx(expected, abs=0.01)


def test_without_intrinsic_motivation_no_option_is_created_but_events_are_logged():
    agent = agent_for(["a"], intrinsic=False)
    agent.start("x")
    agent.step(0.0, "y", {"ping"})
    assert agent.options == [] and agent.last_intrinsic_reward == 0.0
    (event,) = agent.log
    assert event.event == "ping" and event.intrinsic_reward == 0.0 and event.option is None


def test_only_the_configured_salient_events_create_options():
    agent = agent_for(["a"], salient_events=frozenset({"ball"}))
    agent.start("x")
    agent.step(0.0, "y", {"ball", "noise"})
    assert [o.name for o in agent.options] == ["ball"]
    assert {e.event: e.intrinsic_reward for e in agent.events()} == {"ball": 1.0, "noise": 0.0}


def test_simultaneous_events_add_their_intrinsic_rewards():
    agent = agent_for(["a"], alpha=1.0)
    agent.start("x")
    agent.step(0.0, "y", {"bell", "monkey"})
    assert agent.last_intrinsic_reward == 2.0
    assert [o.name for o in agent.options] == ["bell", "monkey"]  # sorted: reproducible


# -- the behaviour value function --------------------------------------------------------------


def test_behaviour_targets_q_learning_for_primitives_and_smdp_planning_without_extra_gamma():
    kb = SkillKB(["a", "b"], GAMMA)
    hop = Option("hop", initiation=["s"], termination=["g", "h"])
    kb.add(hop)
    hop.model.reward["s"] = 0.3
    hop.model.transition["s"] = {"g": 0.5, "h": 0.2}
    agent = agent_for(["a", "b"], skills=kb, alpha=1.0, learn_options=False, epsilon=0.0)
    a1 = agent.start("g")
    agent.step(1.0, "h")  # Q_B(g, a1) = 1
    agent.step(2.0, "s")  # Q_B(h, .) = 2
    agent.step(0.0, "g")
    q_s = agent.q_values("s")
    taken = [c for c, v in q_s.items() if c in ("a", "b") and v != 0.0]
    assert len(taken) == 1 and q_s[taken[0]] == pytest.approx(GAMMA * 1.0)
    assert q_s[hop] == pytest.approx(0.3 + 0.5 * 1.0 + 0.2 * 2.0)
    assert agent.q_values("g")[a1] == pytest.approx(1.0)


def test_terminated_does_not_bootstrap_and_truncated_does():
    for flag, expected in (("terminated", 1.0), ("truncated", 1.0 + GAMMA * 5.0)):
        agent = agent_for(["a"], alpha=1.0)
        agent.start("x")
        agent.step(5.0, "end")  # Q_B(x, a) = 5 so that V(x) = 5
        agent.step(0.0, "x")
        assert agent.step(1.0, "x", **{flag: True}) is None
        assert agent.q_values("x")["a"] == pytest.approx(expected)
        assert agent.current_option is None
        with pytest.raises(WrongState, match="start"):
            agent.step(0.0, "x")


def test_q_values_report_options_only_where_they_are_available():
    agent = agent_for(["a"])
    agent.start("x")
    agent.step(0.0, "y", {"e"})
    assert set(agent.q_values("x")) == {"a", agent.skills["e"]}
    assert set(agent.q_values("elsewhere")) == {"a"}


# -- executing options -------------------------------------------------------------------------


def chain_kb(terminal_in_initiation: bool = False) -> SkillKB:
    """States 0..3, option "go" (learned, Q^o prefers "right") from {0,1,2} to 3."""
    kb = SkillKB(["left", "right"], GAMMA)
    initiation = [0, 1, 2] + ([3] if terminal_in_initiation else [])
    go = Option("go", initiation=initiation, termination=[3])
    kb.add(go)
    for s in initiation:
        go.q[s] = [0.0, 1.0, 0.0]
    return kb


def start_with_option(kb, state, name, **params):
    for seed in range(100):
        agent = agent_for(["left", "right"], seed, skills=kb, epsilon=1.0, **params)
        action = agent.start(state)
        if agent.current_option == name:
            return agent, action
    raise AssertionError("the option was never chosen")


def test_an_option_is_followed_until_its_termination_state():
    agent, action = start_with_option(chain_kb(), 0, "go", learn_options=False)
    seen = [action]
    for s in (1, 2):
        seen.append(agent.step(0.0, s))
        assert agent.current_option == "go"
    agent.step(0.0, 3)
    assert seen == ["right", "right", "right"]
    assert agent.current_option is None  # terminated in 3, where "go" is not available


def test_an_option_started_in_its_termination_state_takes_at_least_one_step():
    agent, action = start_with_option(chain_kb(terminal_in_initiation=True), 3, "go",
                                      learn_options=False)
    assert action == "right" and agent.current_option == "go"


def test_an_option_stops_when_it_leaves_its_initiation_set_or_times_out():
    agent, _ = start_with_option(chain_kb(), 0, "go", learn_options=False)
    agent.step(0.0, 7)  # slipped somewhere "go" is not defined
    assert agent.current_option != "go"
    agent, _ = start_with_option(chain_kb(), 0, "go", learn_options=False, max_option_steps=2)
    agent.step(0.0, 0)
    assert agent.current_option == "go"
    assert agent.option_steps == 2
    agent.step(0.0, 0)  # a third step would exceed the limit: a new decision is made
    assert agent.current_option != "go" or agent.option_steps == 1


def test_learned_options_reach_their_event_and_get_boring():
    """Corridor 0..9; "fwd" from 9 reaches "top" (salient), from where the agent falls to 0."""
    agent = agent_for(["fwd", "back"], seed=3, alpha=0.3)
    s = 0
    a = agent.start(s)
    for _ in range(20_000):
        if s == "top":
            nxt = 0
        elif a == "fwd":
            nxt = "top" if s == 9 else s + 1
        else:
            nxt = max(s - 1, 0)
        a = agent.step(0.0, nxt, {"up"} if nxt == "top" else ())
        s = nxt
    up = agent.skills["up"]
    assert up.initiation == set(range(10)) | {"top"} and up.termination == {"top"}
    assert all(agent.skills.flat_action(up, s) == 0 for s in range(10))  # "fwd"
    assert up.model.p("top", 5) == pytest.approx(GAMMA**5, abs=0.02)
    rewards = [e.intrinsic_reward for e in agent.events("up")]
    assert rewards[0] == 1.0 and np.mean(rewards[-20:]) < 0.2


# -- experiment 3, reproducibility, bad input ---------------------------------------------------


def test_preloaded_options_from_json_are_used_and_not_extended(tmp_path):
    learner = agent_for(["a", "b"])
    learner.start("x")
    learner.step(0.0, "y", {"e"})
    path = tmp_path / "skills.json"
    learner.save_options(str(path))
    kb = SkillKB.load(path)
    agent = agent_for(["a", "b"], skills=kb, intrinsic=False)
    agent.start("x")
    agent.step(0.0, "y", {"e", "other"})
    assert [o.name for o in agent.options] == ["e"]
    assert agent.skills["e"] in agent.q_values("x")
    with pytest.raises(BadArgument, match="actions"):
        agent_for(["b", "a"], skills=SkillKB.load(path))
    with pytest.raises(BadArgument, match="gamma"):
        agent_for(["a", "b"], skills=SkillKB.load(path), gamma=0.8)
    reordered = SkillKB.load(path, actions=["b", "a"])
    assert agent_for(["b", "a"], skills=reordered).options[0].name == "e"


def random_domain_run(seed: int, steps: int = 3000):
    rng = np.random.default_rng(99)
    table = rng.integers(0, 12, size=(12, 3))
    agent = agent_for([0, 1, 2], seed)
    s = 0
    a = agent.start(s)
    actions = [a]
    for _ in range(steps):
        nxt = int(table[s, a])
        a = agent.step(0.0, nxt, {"e3"} if nxt == 3 else {"e7"} if nxt == 7 else ())
        actions.append(a)
        s = nxt
    return actions, agent.log


def test_seeded_runs_are_reproducible():
    assert random_domain_run(5) == random_domain_run(5)
    assert random_domain_run(5)[0] != random_domain_run(6)[0]


def test_bad_input_is_rejected():
    agent = agent_for(["a"])
    with pytest.raises(WrongState, match="start"):
        agent.step(0.0, "x")
    agent.start("x")
    with pytest.raises(WrongType, match="collection"):
        agent.step(0.0, "y", "ping")
    kb = SkillKB(["a"], GAMMA)
    kb.add(Option("ping", initiation=None, policy=lambda s: "a"))
    agent = agent_for(["a"], skills=kb)
    agent.start("x")
    with pytest.raises(BadArgument, match="hand-written"):
        agent.step(0.0, "y", {"ping"})


@pytest.mark.parametrize(
    "bad",
    [dict(alpha=0.0), dict(alpha_model=1.5), dict(gamma=1.0), dict(epsilon=-0.1), dict(tau=-1.0),
     dict(option_reward="intrinsic"), dict(max_option_steps=0), dict(alpha_plan=2.0)],
)
def test_params_are_validated(bad):
    with pytest.raises(BadArgument, match=next(iter(bad))):
        IMRLParams(**bad)


# -- SMDP discounting by time (D17) and no growth across an episode's end (D18) ----------------


def test_discount_follows_the_actions_duration_with_a_time_unit():
    for unit, duration, expected in ((None, 4.0, GAMMA), (2.0, 4.0, GAMMA**2), (2.0, 1.0,
                                                                                 GAMMA**0.5)):
        agent = agent_for(["a"], alpha=1.0, time_unit=unit)
        agent.start("x")
        agent.step(5.0, "end", duration=1.0)  # Q_B(x, a) = 5 so that V(x) = 5
        agent.step(0.0, "x", duration=0.0)
        agent.step(1.0, "x", duration=duration)
        assert agent.q_values("x")["a"] == pytest.approx(1.0 + expected * 5.0)


def test_a_k_unit_option_model_discounts_gamma_to_the_k():
    """A chain s0 -> s1 -> s2 (the event) of steps lasting 1.5 and 2.5 units: the learned
    option's model for s0 converges to P(s2 | s0) = gamma ** 4, one primitive model step each
    (SPS-98: an option lasting k time units is discounted gamma^k)."""
    agent = agent_for(["go"], alpha_model=1.0, epsilon=0.0, time_unit=1.0)
    for _ in range(30):
        agent.start("s0")
        agent.step(0.0, "s1", duration=1.5)
        agent.step(0.0, "s2", {"goal"}, duration=2.5)
        agent.step(0.0, "s0", truncated=True, duration=1.0)
    model = agent.skills["goal"].model
    assert model.transition["s1"] == pytest.approx({"s2": GAMMA**2.5})
    assert model.transition["s0"] == pytest.approx({"s2": GAMMA**4.0})


def test_a_time_unit_needs_durations_and_travels_with_the_options(tmp_path):
    agent = agent_for(["a", "b"], time_unit=0.5)
    agent.start("x")
    for bad in (None, -1.0, float("nan"), True):
        with pytest.raises(BadArgument, match="duration"):
            agent.step(0.0, "y", duration=bad)
    agent.step(0.0, "y", {"e"}, duration=0.7)
    path = tmp_path / "skills.json"
    agent.save_options(str(path))
    assert SkillKB.load(path).time_unit == 0.5
    agent_for(["a", "b"], skills=SkillKB.load(path), time_unit=0.5)
    with pytest.raises(BadArgument, match="per decision"):
        agent_for(["a", "b"], skills=SkillKB.load(path))
    with pytest.raises(BadArgument, match="time_unit"):
        IMRLParams(time_unit=0.0)
    with pytest.raises(BadArgument, match="time_unit"):
        SkillKB(["a"], GAMMA, time_unit=-2.0)


@pytest.mark.parametrize("grow", [True, False])
def test_initiation_growth_across_an_episodes_end_is_optional(grow):
    """The episode ends on a pat; the state the caller reports after it (the room reset) is in
    the option's initiation set. With grow_at_episode_end=False the state before the end does
    not join the set through that state, which no action led to."""
    agent = agent_for(["a"], grow_at_episode_end=grow)
    agent.start("p")
    agent.step(0.0, "q", {"e"})  # creates e: p in I, q a termination state
    agent.step(0.0, "p", terminated=True)  # start over; "p" is where the reset put us
    agent.start("before")
    agent.step(1.0, "p", terminated=True)  # the pat; the next state is the reset's
    assert ("before" in agent.skills["e"].initiation) is grow


# -- SPS-99 interruption (D19) and why executions end ---------------------------------------------


def option_at_0_after_a_reward_in_1(interrupt: bool) -> IMRLAgent:
    """An agent that was rewarded for a primitive in state 1 (Q_B(1, it) = alpha > 0 = Q_B(1, go):
    "go" has no model yet), then chose "go" in 0."""
    for seed in range(100):
        agent = agent_for(["left", "right"], seed, skills=chain_kb(), epsilon=1.0,
                          learn_options=False, interrupt_options=interrupt)
        agent.start(1)
        agent.step(1.0, 3, terminated=True)
        agent.start(0)
        if agent.current_option == "go":
            return agent
    raise AssertionError("the option was never chosen")


def test_an_option_is_interrupted_where_another_choice_is_worth_more():
    q1 = option_at_0_after_a_reward_in_1(interrupt=True).q_values(1)
    assert max(q1.values()) > q1[next(o for o in q1 if getattr(o, "name", None) == "go")]
    going_on = option_at_0_after_a_reward_in_1(interrupt=False)
    going_on.step(0.0, 1)
    assert going_on.current_option == "go" and going_on.option_steps == 2
    interrupted = option_at_0_after_a_reward_in_1(interrupt=True)
    interrupted.step(0.0, 1)
    assert interrupted.last_stop == "interrupted"
    assert interrupted.current_option != "go" or interrupted.option_steps == 1  # a new choice


def test_ties_do_not_interrupt_and_every_end_has_its_reason():
    agent, _ = start_with_option(chain_kb(), 0, "go", learn_options=False, interrupt_options=True)
    assert agent.last_stop is None
    agent.step(0.0, 1)  # Q_B(1) all zero: nothing is known to be better
    agent.step(0.0, 2)
    assert agent.current_option == "go" and agent.option_steps == 3
    agent.step(0.0, 3)
    assert agent.last_stop == "terminated"
    agent, _ = start_with_option(chain_kb(), 0, "go", learn_options=False)
    agent.step(0.0, 7)
    assert agent.last_stop == "left_initiation"
    agent, _ = start_with_option(chain_kb(), 0, "go", learn_options=False, max_option_steps=1)
    agent.step(0.0, 0)
    assert agent.last_stop == "time_out"
    agent, _ = start_with_option(chain_kb(), 0, "go", learn_options=False)
    agent.step(1.0, 1, terminated=True)
    assert agent.last_stop == "episode_end"

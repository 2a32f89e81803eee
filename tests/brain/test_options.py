"""Options framework: intra-option / SMDP model learning, intra-option Q, persistence.

Each pitfall of imrl-options.md §3.5 that applies to this layer has a test named after it.
"""

from __future__ import annotations

import contextlib
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from brain.core.errors import BadDocument
from brain.core.models import (
    TERMINAL,
    OptionModel,
    decode_state,
    encode_state,
    exact_option_model,
    primitive_model,
    value_iteration,
)
from brain.core.options import Option, SkillKB
from protocols.errors import BadArgument, WrongType

GAMMA = 0.9


def corridor(n: int = 6, slip: float = 0.2, step_reward: float = -0.05):
    """States 0..n-1, actions L/R that slip to the opposite move with probability ``slip``."""
    def move(s: int, d: int) -> int:
        return min(max(s + d, 0), n - 1)

    transitions = {}
    for s in range(n):
        transitions[s] = {}
        for a, d in (("L", -1), ("R", 1)):
            outcomes: dict[int, float] = {}
            for prob, dd in ((1 - slip, d), (slip, -d)):
                x = move(s, dd)
                outcomes[x] = outcomes.get(x, 0.0) + prob
            transitions[s][a] = [(p, x, step_reward) for x, p in outcomes.items()]
    return transitions


def sample(transitions, s, a, rng):
    outcomes = transitions[s][a]
    u, acc = rng.random(), 0.0
    for p, x, r in outcomes:
        acc += p
        if u < acc:
            return x, r
    return outcomes[-1][1], outcomes[-1][2]


GOAL = 5  # corridor()'s right end


def go_right(s: int) -> str:
    """The policy of the option "walk right to the goal"."""
    return "R"


def at_goal(s: int) -> float:
    """That option's termination: certain at the goal, never before."""
    return 1.0 if s == GOAL else 0.0


# -- primitive and chain models ----------------------------------------------------------------


def test_primitive_option_model_tends_to_gamma_and_reward():
    kb = SkillKB(["go", "stay"], GAMMA)
    prim = Option.primitive("go")
    kb.add(prim)
    for _ in range(200):
        kb.update_models("s", kb.action_index("go"), 0.7, "t", alpha=0.25)
    assert prim.model.p("t", "s") == pytest.approx(GAMMA, abs=1e-9)
    assert prim.model.r("s") == pytest.approx(0.7, abs=1e-9)
    assert sum(prim.model.row("s").values()) <= GAMMA + 1e-12


def test_chain_of_length_k_gives_gamma_power_k_and_discounted_reward_sum():
    k = 4
    rewards = [0.5, -1.0, 2.0, 0.25]
    kb = SkillKB(["right"], GAMMA)
    chain = kb.add(Option("chain", initiation=None, policy=lambda s: "right",
                          termination=[k])) - kb.n_actions
    option = kb.options[chain]
    for _ in range(300):
        for s in range(k):
            kb.update_models(s, 0, rewards[s], s + 1, alpha=0.3)
    assert option.model.p(k, 0) == pytest.approx(GAMMA**k, abs=1e-6)
    expected = sum(GAMMA**j * r for j, r in enumerate(rewards))
    assert option.model.r(0) == pytest.approx(expected, abs=1e-6)
    # Only the termination state carries mass: intermediate states are never predicted.
    assert set(option.model.row(0)) == {k}


def test_smdp_and_intra_option_model_learning_agree_with_the_true_model():
    """SPS-98 Fig. 9 setting: executions of one option, learned both ways from the same data."""
    mdp = corridor(slip=0.2)
    truth = exact_option_model(mdp, go_right, at_goal, GAMMA)
    smdp, intra = OptionModel(), OptionModel()
    rng = np.random.default_rng(4)
    for n in range(1, 3001):
        s, ret, k = 0, 0.0, 0
        while s != GOAL:
            x, r = sample(mdp, s, "R", rng)
            intra.intra_option_update(s, r, x, at_goal(x), alpha=0.05, gamma=GAMMA)
            ret += GAMMA**k * r
            k += 1
            s = x
        smdp.smdp_update(0, ret, k, GOAL, alpha=1.0 / n, gamma=GAMMA)  # sample average
    for model in (smdp, intra):
        assert model.p(GOAL, 0) == pytest.approx(truth.p(GOAL, 0), abs=0.02)
        assert model.r(0) == pytest.approx(truth.r(0), abs=0.02)
    assert set(smdp.row(0)) == set(intra.row(0)) == {GOAL}


# -- pitfalls ----------------------------------------------------------------------------------


def test_pitfall1_rows_are_discounted_and_never_renormalised():
    model = OptionModel()
    rng = np.random.default_rng(0)
    seen_a = []
    for _ in range(4000):
        x = "a" if rng.random() < 0.3 else "b"
        model.intra_option_update("s", 0.0, x, 1.0, alpha=0.1, gamma=GAMMA)
        seen_a.append(model.p("a", "s"))
    assert sum(model.row("s").values()) == pytest.approx(GAMMA, abs=1e-9)
    assert np.mean(seen_a[1000:]) == pytest.approx(0.3 * GAMMA, abs=0.02)


def test_pitfall1_model_backups_have_no_extra_gamma():
    """Q^o(s, o') <- R^{o'}(s) + sum_x P^{o'}(x|s) U^o(x), P already discounted."""
    kb = SkillKB(["a", "b"], GAMMA)
    goal = Option("goal", initiation=["s", "x"], termination=["g"], terminal_value=2.0)
    helper = Option("helper", initiation=["s"], policy=lambda s: "b", termination=["x", "g"])
    kb.add(goal)
    kb.add(helper)
    helper.model.reward["s"] = 0.3
    helper.model.transition["s"] = {"x": 0.5, "g": 0.2, TERMINAL: 0.1}
    goal.q["x"] = [0.4, 0.7, 0.0, 0.0]  # V^goal(x) = 0.7
    kb.update_option_values("s", kb.action_index("a"), 0.0, "x", alpha=1.0)
    q_via_helper = goal.q["s"][kb.choice_index(helper)]
    assert q_via_helper == pytest.approx(0.3 + 0.5 * 0.7 + 0.2 * 2.0 + 0.1 * 0.0)
    # The primitive backup in the same call does use gamma: r + gamma * V^goal(x).
    assert goal.q["s"][kb.action_index("a")] == pytest.approx(GAMMA * 0.7)


def test_pitfall2_consistency_two_options_sharing_the_action_are_both_updated():
    kb = SkillKB(["a", "b"], GAMMA)
    o1 = Option("o1", initiation=None, policy=lambda s: "a", termination=["t"])
    o2 = Option("o2", initiation=None, policy=lambda s: "a", termination=["t"])
    o3 = Option("o3", initiation=None, policy=lambda s: "b", termination=["t"])
    for o in (o1, o2, o3):
        kb.add(o)
    updated = kb.update_models("s", kb.action_index("a"), 1.0, "t", alpha=0.5)
    assert updated == [o1, o2]
    assert o1.model.p("t", "s") == o2.model.p("t", "s") == pytest.approx(0.5 * GAMMA)
    assert o3.model.row("s") == {} and o3.model.r("s") == 0.0


def test_pitfall2_options_sharing_a_sub_option_are_updated_with_it():
    kb = SkillKB(["a", "b"], GAMMA)
    sub = Option("sub", initiation=None, policy=lambda s: "a", termination=["t"])
    p1 = Option("p1", initiation=["s"], termination=["u"])
    p2 = Option("p2", initiation=["s"], termination=["v"])
    other = Option("other", initiation=["s"], termination=["w"])
    outside = Option("outside", initiation=["elsewhere"], termination=["w"])
    for o in (sub, p1, p2, other, outside):
        kb.add(o)
    i_sub = kb.choice_index(sub)
    p1.q["s"] = [0.1, 0.2, 0.9, 0.0, 0.0, 0.0, 0.0]
    p2.q["s"] = [0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    other.q["s"] = [0.0, 0.8, 0.1, 0.0, 0.0, 0.0, 0.0]
    assert kb.greedy_choice(p1, "s") == i_sub
    assert kb.flat_action(p1, "s") == kb.action_index("a")
    updated = kb.update_models("s", kb.action_index("a"), 0.0, "t", alpha=1.0)
    assert updated == [sub, p1, p2]
    assert other.model.row("s") == {} and outside.model.row("s") == {}


def test_pitfall3_the_consistent_option_is_updated_not_another_one():
    kb = SkillKB(["a", "b"], GAMMA)
    wrong = Option("wrong", initiation=None, policy=lambda s: "b", termination=["t"])
    right = Option("right", initiation=None, policy=lambda s: "a", termination=["t"])
    kb.add(wrong)
    kb.add(right)
    alone = OptionModel()
    for s, x in (("s", "m"), ("m", "t"), ("s", "m")):
        kb.update_models(s, kb.action_index("a"), 1.0, x, alpha=0.5)
        alone.intra_option_update(s, 1.0, x, right.beta(x), alpha=0.5, gamma=GAMMA)
    assert wrong.model.transition == {} and wrong.model.reward == {}
    assert right.model.transition == alone.transition
    assert right.model.reward == alone.reward


def test_pitfall4_target_is_built_from_the_row_of_the_next_state():
    model = OptionModel()
    model.transition["s1"] = {"g": 0.5}  # P(g | s1): the row of s_{t+1}
    model.transition["z"] = {"s1": 0.7}  # a column entry "into s1" that must not be used
    model.intra_option_update("s0", 0.0, "s1", beta_next=0.0, alpha=0.4, gamma=GAMMA)
    assert model.p("g", "s0") == pytest.approx(0.4 * GAMMA * 0.5)
    assert model.p("s1", "s0") == 0.0


def test_intra_option_self_loop_uses_the_old_row():
    model = OptionModel()
    model.transition["s"] = {"g": 0.6}
    model.intra_option_update("s", 0.0, "s", beta_next=0.0, alpha=0.5, gamma=GAMMA)
    assert model.p("g", "s") == pytest.approx(0.5 * 0.6 + 0.5 * GAMMA * 0.6)


def test_pitfall5_smdp_first_visit_is_not_zero_and_sample_average_is_exact():
    model = OptionModel()
    model.smdp_update("s", 0.0, 2, "x", alpha=1.0, gamma=GAMMA)
    assert model.p("x", "s") == pytest.approx(GAMMA**2)
    model = OptionModel()
    for n in range(1, 1001):
        model.smdp_update("s", 0.0, 2, "x", alpha=1.0 / n, gamma=GAMMA)
    assert model.p("x", "s") == pytest.approx(0.81, abs=1e-9)
    with pytest.raises(BadArgument, match="at least one step"):
        model.smdp_update("s", 0.0, 0, "x", alpha=0.5, gamma=GAMMA)


# -- against ground truth ----------------------------------------------------------------------


def test_off_policy_model_learning_matches_on_policy_and_the_true_model():
    mdp = corridor()
    truth = exact_option_model(mdp, go_right, at_goal, GAMMA)
    learned = {}
    for mode in ("on", "off"):
        kb = SkillKB(["L", "R"], GAMMA)
        opt = Option("right", initiation=None, policy=go_right, beta=at_goal)
        kb.add(opt)
        rng = np.random.default_rng(1)
        s = 0
        for _ in range(40_000):
            a = "R" if mode == "on" or rng.random() < 0.5 else "L"
            x, r = sample(mdp, s, a, rng)
            kb.update_models(s, kb.action_index(a), r, x, alpha=0.05)
            s = 0 if x == GOAL and mode == "on" else x
        learned[mode] = opt.model
    for s in range(GOAL):
        for mode in ("on", "off"):
            assert learned[mode].p(GOAL, s) == pytest.approx(truth.p(GOAL, s), abs=0.05)
            assert learned[mode].r(s) == pytest.approx(truth.r(s), abs=0.05)
        assert learned["on"].p(GOAL, s) == pytest.approx(learned["off"].p(GOAL, s), abs=0.06)


def test_exact_model_of_a_primitive_is_gamma_times_transition():
    mdp = corridor(slip=0.25)
    model = primitive_model(mdp, "R", GAMMA)
    assert model.p(3, 2) == pytest.approx(0.75 * GAMMA)
    assert model.p(1, 2) == pytest.approx(0.25 * GAMMA)
    assert model.r(2) == pytest.approx(-0.05)


def test_intra_option_q_with_random_behaviour_reaches_q_star_from_svi():
    """SPS Theorem 3 / Fig. 10 for the paper's Fig. 1 rules: Q^o over L, R and another option."""
    mdp = corridor(n=6, slip=0.2, step_reward=-0.05)
    goal, lam = 5, 1.0
    kb = SkillKB(["L", "R"], GAMMA)
    learned = Option("to_goal", initiation=range(6), termination=[goal], terminal_value=lam)

    def left(s):
        return "L"

    def at_wall(s):
        return 1.0 if s == 0 else 0.0

    home = Option("home", initiation=range(1, 6), policy=left, beta=at_wall)
    kb.add(learned)
    kb.add(home)
    home.model = exact_option_model(mdp, left, at_wall, GAMMA, states=range(1, 6))

    rng = np.random.default_rng(7)
    s = 0
    for t in range(60_000):
        a = "L" if rng.random() < 0.5 else "R"
        x, r = sample(mdp, s, a, rng)
        alpha = max(0.02, 1.0 / (1.0 + t / 500.0))
        kb.update_option_values(s, kb.action_index(a), r, x, alpha=alpha)
        s = x

    models = [primitive_model(mdp, "L", GAMMA), primitive_model(mdp, "R", GAMMA),
              OptionModel(), home.model]
    i_self, i_home = kb.choice_index(learned), kb.choice_index(home)

    def available(s, c):
        return c != i_self and (c != i_home or home.can_start(s))

    q_star = value_iteration(range(6), models, available, beta=learned.beta, terminal_value=lam)
    for s in range(6):
        for c in range(4):
            if available(s, c):
                assert learned.q[s][c] == pytest.approx(q_star[s][c], abs=0.03), (s, c)
    # The learned policy is the optimal one: head right.
    assert all(kb.flat_action(learned, s) == kb.action_index("R") for s in range(5))


# -- policies ----------------------------------------------------------------------------------


def test_greedy_ties_take_the_first_choice_and_unknown_states_default_to_it():
    kb = SkillKB(["a", "b", "c"], GAMMA)
    o = Option("o", initiation=["s"], termination=["t"])
    kb.add(o)
    assert kb.flat_action(o, "never-seen") == 0
    o.q["s"] = [0.2, 0.5, 0.5, 0.0]
    assert kb.greedy_choice(o, "s") == 1


def two_options_in_s() -> tuple[SkillKB, Option, Option]:
    """Primitives a, b and two learned options o1, o2 that may both start in "s"."""
    kb = SkillKB(["a", "b"], GAMMA)
    o1 = Option("o1", initiation=["s"], termination=["t"])
    o2 = Option("o2", initiation=["s"], termination=["u"])
    kb.add(o1)
    kb.add(o2)
    return kb, o1, o2


def test_sub_option_that_calls_back_its_caller_is_skipped():
    kb, o1, o2 = two_options_in_s()
    o1.q["s"] = [0.1, 0.3, 0.0, 0.9]  # o1 prefers o2, then b
    o2.q["s"] = [0.2, 0.0, 0.8, 0.0]  # o2 prefers o1: of no use to o1 here
    assert kb.flat_action(o1, "s") == kb.action_index("b")
    assert kb.flat_action(o2, "s") == kb.action_index("a")


def test_flat_path_names_the_sub_options_the_action_came_through():
    kb, o1, o2 = two_options_in_s()
    o1.q["s"] = [0.1, 0.3, 0.0, 0.9]  # o1 calls o2 ...
    o2.q["s"] = [0.2, 0.7, 0.0, 0.0]  # ... which takes b
    assert kb.flat_path(o1, "s") == (kb.action_index("b"), (o1, o2))
    assert kb.flat_path(o2, "s") == (kb.action_index("b"), (o2,))
    o2.q["s"] = [0.2, 0.0, 0.8, 0.0]  # o2 now calls back o1: o1 takes b itself
    kb.forget_cached("s")
    assert kb.flat_path(o1, "s") == (kb.action_index("b"), (o1,))


def test_initiation_grows_backwards_and_invalidates_cached_choices():
    kb = SkillKB(["a", "b"], GAMMA)
    o = Option("o", initiation=["s1"], termination=["g"])
    p = Option("p", initiation=["s0"], termination=["h"])
    kb.add(o)
    kb.add(p)
    p.q["s0"] = [0.1, 0.0, 0.5, 0.0]  # p would like o in s0, but o is not available there yet
    assert kb.flat_action(p, "s0") == 0
    assert kb.grow_initiation("s0", "s1") is True
    assert "s0" in o.initiation and "s0" in p.initiation
    assert kb.greedy_choice(p, "s0") == kb.choice_index(o)
    assert kb.grow_initiation("x", "g") is True  # reaching a termination state grows I too
    assert "x" in o.initiation and "x" not in p.initiation
    assert kb.grow_initiation("y", "nowhere") is False


def test_not_nested_options_choose_primitives_only():
    kb = SkillKB(["a", "b"], GAMMA, nested=False)
    o1 = Option("o1", initiation=["s"], termination=["t"])
    o2 = Option("o2", initiation=["s"], termination=["u"])
    kb.add(o1)
    kb.add(o2)
    o2.model.reward["s"] = 5.0
    kb.update_option_values("s", 0, 0.0, "t", alpha=1.0)
    assert o1.q["s"][kb.choice_index(o2)] == 0.0
    assert kb.available("s", owner=o1) == [0, 1]
    assert kb.available("s") == [0, 1, 2, 3]


# -- validation and persistence ----------------------------------------------------------------


def test_bad_construction_is_rejected():
    with pytest.raises(BadArgument, match="at least one"):
        SkillKB([], GAMMA)
    with pytest.raises(BadArgument, match="unique"):
        SkillKB(["a", "a"], GAMMA)
    with pytest.raises(BadArgument, match="gamma"):
        SkillKB(["a"], 1.0)
    with pytest.raises(BadArgument, match="initiation"):
        Option("o", initiation=None)
    with pytest.raises(BadArgument, match="name"):
        Option("", initiation=[])
    kb = SkillKB(["a"], GAMMA)
    kb.add(Option("o", initiation=[]))
    with pytest.raises(BadArgument, match="already exists"):
        kb.add(Option("o", initiation=[]))
    kb.add(Option("bad", initiation=None, policy=lambda s: "zz"))
    with pytest.raises(BadArgument, match="unknown primitive"):
        kb.flat_action(kb["bad"], "s")


STATES = [("ball", "near", True, 3), ("ball", "lost", False, 0), ("sound", None, True, -2),
          ("nested", ("x", 1), False, 7)]


def learned_kb(actions=("explore", "approach", "capture")) -> SkillKB:
    kb = SkillKB(actions, GAMMA, q_init=0.0)
    o = Option("acquire", initiation=STATES[:3], termination=[STATES[3]], terminal_value=2.0,
               event="captured")
    p = Option("sound", initiation=STATES[1:], termination=[STATES[0]], event="near_sound")
    kb.add(o)
    kb.add(p)
    o.q[STATES[0]] = [0.1, 0.2, 0.3, 0.0, 0.4]
    o.q[STATES[1]] = [0.5, 0.6, 0.7]  # a short row, made before p existed
    o.model.reward[STATES[0]] = -0.25
    o.model.intrinsic[STATES[1]] = 0.375
    o.model.transition[STATES[0]] = {STATES[3]: 0.5, TERMINAL: 0.125}
    p.model.transition[STATES[2]] = {STATES[0]: 0.75}
    return kb


def test_json_round_trip_keeps_sets_values_and_models(tmp_path):
    kb = learned_kb()
    path = tmp_path / "skills.json"
    kb.save(path)
    back = SkillKB.load(path)
    assert back.actions == kb.actions and back.gamma == kb.gamma
    assert [o.name for o in back] == ["acquire", "sound"]
    for a, b in zip(kb, back, strict=True):
        assert a.initiation == b.initiation and a.termination == b.termination
        assert a.event == b.event and a.terminal_value == b.terminal_value
        assert a.model.reward == b.model.reward and a.model.transition == b.model.transition
        assert a.model.intrinsic == b.model.intrinsic
    assert back["acquire"].q[STATES[0]] == [0.1, 0.2, 0.3, 0.0, 0.4]
    assert back["acquire"].q[STATES[1]] == [0.5, 0.6, 0.7, 0.0, 0.0]
    assert back["acquire"].model.p(TERMINAL, STATES[0]) == 0.125
    # The loaded options act exactly as the saved ones.
    for s in STATES:
        for o, o2 in zip(kb, back, strict=True):
            assert kb.flat_action(o, s) == back.flat_action(o2, s)


def test_loading_with_reordered_actions_remaps_q_rows():
    data = json.loads(json.dumps(learned_kb().to_json()))
    back = SkillKB.from_json(data, actions=["capture", "explore", "approach"])
    row = back["acquire"].q[STATES[0]]
    assert row == [0.3, 0.1, 0.2, 0.0, 0.4]
    assert back.choice(back.flat_action(back["acquire"], STATES[0])) == "capture"


def test_loading_bad_documents_raises_bad_document(tmp_path):
    good = learned_kb().to_json()
    with pytest.raises(BadDocument, match="differ"):
        SkillKB.from_json(good, actions=["explore", "approach"])
    with pytest.raises(BadDocument, match="not an"):
        SkillKB.from_json({"format": "something-else"})
    with pytest.raises(BadDocument, match="version"):
        SkillKB.from_json(dict(good, version=99))
    with pytest.raises(BadDocument, match="malformed"):
        SkillKB.from_json({k: v for k, v in good.items() if k != "options"})
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(BadDocument, match="not JSON"):
        SkillKB.load(path)


def test_hand_written_options_refuse_to_be_saved():
    kb = SkillKB(["a"], GAMMA)
    kb.add(Option("fixed", initiation=None, policy=lambda s: "a"))
    with pytest.raises(WrongType, match="hand-written"):
        kb.to_json()


def test_save_is_atomic_when_encoding_fails(tmp_path):
    path = tmp_path / "skills.json"
    learned_kb().save(path)
    before = path.read_text()
    kb = learned_kb()
    kb["acquire"].initiation.add(frozenset({1}))  # not encodable
    with pytest.raises(WrongType, match="cannot encode"):
        kb.save(path)
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["skills.json"]


scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**62), 2**62),
                    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=8))
states = st.recursive(scalars, lambda inner: st.tuples(inner, inner) | st.tuples(inner),
                      max_leaves=8)


@given(states)
@settings(max_examples=100, deadline=None)
def test_state_codec_round_trips_through_json(state):
    back = decode_state(json.loads(json.dumps(encode_state(state))))
    assert back == state and type(back) is type(state)
    assert hash(back) == hash(state)


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False),
              st.text(max_size=6)),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                                  max_size=3),
    max_leaves=6,
)
GOOD_DOC = learned_kb().to_json()
OPTION_FIELDS = sorted(GOOD_DOC["options"][0])


@given(json_values, st.sampled_from(["options", "actions", "gamma", "q_init", "nested"]),
       st.sampled_from(OPTION_FIELDS))
@settings(max_examples=150, deadline=None)
def test_decoding_corrupt_documents_raises_only_bad_argument(value, top_field, option_field):
    """Whatever is wrong with a document, loading fails with BadArgument (BadDocument for its
    form), never anything else."""
    record = dict(GOOD_DOC["options"][0], **{option_field: value})
    for doc in (value, dict(GOOD_DOC, **{top_field: value}),
                dict(GOOD_DOC, options=[record])):
        with contextlib.suppress(BadArgument):
            SkillKB.from_json(doc)
    with contextlib.suppress(BadDocument):
        decode_state(value)


def test_model_values_stay_finite_and_bounded_under_random_updates():
    rng = np.random.default_rng(3)
    model = OptionModel()
    for _ in range(5000):
        s, x = int(rng.integers(5)), int(rng.integers(5))
        model.intra_option_update(s, float(rng.normal()), x, float(rng.random() < 0.3),
                                  alpha=0.2, gamma=GAMMA)
    for row in model.transition.values():
        assert 0.0 <= sum(row.values()) <= GAMMA + 1e-9
        assert all(v >= 0.0 and math.isfinite(v) for v in row.values())

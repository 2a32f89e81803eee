"""The Gymnasium env over a robot: conformance (check_env), robot-time control periods, the
observation rule, actions through the Robot's safety, rewards and closing."""

import math
import time
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from aibo_driver import InvalidCommand, connect
from aibo_driver.gym.env import (
    ACTION_FIELDS,
    ENV_ID,
    MAX_AGE,
    OBSERVATION_HIGH,
    OBSERVATION_LOW,
    AiboEnv,
    back_pat_reward,
    encode_observation,
    register,
)
from aibo_driver.perception.perceiver import Observation, Perception
from protocols import ers7

URL = "emulator://?lockstep=1&seed=3"
F = {name: i for i, name in enumerate(Observation.FIELDS)}


@pytest.fixture
def env():
    e = AiboEnv(URL)
    yield e
    e.close()


def test_check_env_passes_on_the_lockstep_emulator_without_warnings():
    register()
    register()  # idempotent
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        made = gymnasium.make(ENV_ID)  # emulator://?lockstep=1 by default
        check_env(made.unwrapped)
        made.close()
        made = gymnasium.make(f"aibo_driver.gym.env:{ENV_ID}", robot=URL, max_episode_steps=3)
        made.reset(seed=0)
        steps = [made.step(made.action_space.sample())[3] for _ in range(3)]
        assert steps == [False, False, True]  # the TimeLimit wrapper truncates
        made.close()
        direct = AiboEnv(URL)
        check_env(direct)
        direct.close()
    noise = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert noise == []
    assert gymnasium.spec(ENV_ID).nondeterministic


def test_each_step_is_one_control_period_of_robot_time(env):
    obs, info = env.reset(seed=0)
    times = [info["robot_time"]]
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
        times.append(info["robot_time"])
        assert obs[F["robot_time"]] == pytest.approx(info["robot_time"], abs=1e-3)
        assert (reward, terminated, truncated) == (0.0, False, False)
    assert np.allclose(np.diff(times), 0.096, atol=1e-9)
    assert info["latency_ms"] == 0.0 and info["overrun_ms"] == 0.0  # lockstep: all data in
    camera = env.robot.camera()
    assert info["frame_age_ms"] == pytest.approx((env.robot.time() - camera.robot_time) * 1e3)
    assert info["dropped_frames"] == 2  # three frames per period; the policy sees the last
    assert info["audio_gaps"] == 0 and info["steps"] == 5


def test_dropped_frames_counts_frames_at_the_cameras_own_rate():
    # 10.4 frames/s: one frame every 3 cycles = one per 96 ms control period, none dropped.
    env = AiboEnv(URL + "&fps=10.4")
    try:
        env.reset(seed=0)
        dropped = [env.step(np.zeros(4, np.float32))[4]["dropped_frames"] for _ in range(6)]
    finally:
        env.close()
    assert dropped == [0] * 6


def test_observations_follow_the_documented_nan_rule():
    missing = Perception().observation()  # nothing received yet: NaN wherever data is missing
    assert np.isnan(missing.to_vector()).sum() > 30
    vec = encode_observation(missing)
    assert vec.dtype == np.float32 and np.all(np.isfinite(vec))
    assert vec[F["camera_age"]] == vec[F["audio_age"]] == MAX_AGE  # never received
    assert vec[F["robot_time"]] == 0.0
    assert vec[F["ball.x"]] == vec[F["ball.y"]] == 0.0
    assert vec[F["tone.left_db"]] == vec[F["whistle.right_db"]] == -100.0
    far = ers7.device("distance").range[1]
    assert vec[F["distances.distance"]] == pytest.approx(far)
    assert vec[F["accel.accelZ"]] == vec[F["joints.headPan"]] == 0.0
    # values outside the bounds are clipped; values inside pass unchanged
    wild = np.zeros(len(F))
    wild[F["camera_age"]], wild[F["ball.pink_fraction"]], wild[F["joints.neck"]] = 99.0, 0.25, -0.5
    vec = encode_observation(Observation.from_vector(wild))
    assert vec[F["camera_age"]] == MAX_AGE and vec[F["ball.pink_fraction"]] == 0.25
    assert vec[F["joints.neck"]] == np.float32(-0.5)
    assert np.all(OBSERVATION_LOW < OBSERVATION_HIGH)


def test_live_observations_are_the_perception_vector_made_finite(env):
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        raw = env.robot.observe().to_vector(np.float32)
        assert obs in env.observation_space
        kept = np.isfinite(raw) & (raw >= OBSERVATION_LOW) & (raw <= OBSERVATION_HIGH)
        assert np.array_equal(obs[kept], raw[kept])
        obs, *_ = env.step(env.action_space.sample())


def _hold(env, action, steps):
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.asarray(action, np.float32))
    return obs, info


def test_actions_walk_and_point_the_head_within_the_safety_limits(env):
    assert ACTION_FIELDS == ("forward", "turn", "pan", "tilt")
    env.reset(seed=2)
    pan_hi = ers7.joint("headPan").limit[1]
    neck_lo = ers7.joint("neck").limit[0]
    obs, info = _hold(env, [0, 0, 1, 1], 12)  # pan fully left, neck up
    assert obs[F["joints.headPan"]] == pytest.approx(pan_hi, abs=0.1)
    obs, info = _hold(env, [0, 0, 5, 1], 6)  # beyond the range: the Robot clamps it
    assert obs[F["joints.headPan"]] <= pan_hi + 0.02
    obs, info = _hold(env, [0, 0, 0, -1], 15)  # head centred, neck fully down: Check Ball pose
    assert obs[F["joints.neck"]] == pytest.approx(neck_lo, abs=0.1)
    assert obs[F["ball.head_down"]] == 1.0
    legs = []
    for _ in range(10):
        obs, _, _, _, info = env.step(np.array([1, -1, 0, 0], np.float32))
        legs.append(obs[F["joints.legLF1"]])
    assert info["forward"] > 0.1 and info["turn"] < -1.0  # the realised walk speeds
    assert max(legs) - min(legs) > 0.1  # the legs walk
    with pytest.raises(InvalidCommand):
        env.step(np.array([0, 0, np.nan, 0]))
    with pytest.raises(InvalidCommand):
        env.step(np.zeros(3))


def test_tilt_can_drive_the_nod_joint_instead():
    with AiboEnv(URL, tilt_joint="headTilt") as nod:
        nod.reset(seed=0)
        obs, _ = _hold(nod, [0, 0, 0, 1], 12)
    assert obs[F["joints.headTilt"]] == pytest.approx(ers7.joint("headTilt").limit[1], abs=0.1)


def test_reward_fn_sees_the_observation_and_back_pat_reward():
    env = AiboEnv(URL, reward_fn=lambda o, a, info: o.ball.pink_fraction + a[0])
    try:
        env.reset(seed=0)
        obs, reward, *_ = env.step(np.array([0.5, 0, 0, 0], np.float32))
        assert reward == pytest.approx(obs[F["ball.pink_fraction"]] + 0.5, abs=1e-6)
    finally:
        env.close()
    vector = np.zeros(len(F))
    assert back_pat_reward(Observation.from_vector(vector), np.zeros(4), {}) == 0.0
    vector[F["back_pat"]] = 1.0
    assert back_pat_reward(Observation.from_vector(vector), np.zeros(4), {}) == 1.0


def test_render_gives_the_camera_as_rgb():
    with AiboEnv(URL, render_mode="rgb_array") as env:
        env.reset(seed=0)
        image = env.render()
    assert image.shape == (160, 208, 3) and image.dtype == np.uint8 and image.any()


def test_close_closes_only_a_robot_the_env_opened():
    env = AiboEnv(URL)
    robot = env.robot
    env.close()
    env.close()
    assert not robot.connected
    with connect(URL) as robot:
        env = AiboEnv(robot, control_period=0.064)
        env.reset(seed=0)
        env.step(np.array([1, 0, 0, 0], np.float32))
        env.close()
        assert robot.connected
        robot.advance(1.0)  # walking was stopped by close(): the legs stand still
        before = robot.sensors().joints["legLF1"]
        robot.advance(0.5)
        assert robot.sensors().joints["legLF1"] == pytest.approx(before, abs=1e-3)


def test_bad_configuration_is_refused():
    for kwargs in ({"control_period": 0.01}, {"control_period": 0.1005}, {"tilt_joint": "ear"}):
        with pytest.raises(InvalidCommand):
            AiboEnv(URL, **kwargs)


@pytest.mark.realtime
def test_real_time_steps_keep_a_robot_time_grid():
    period = 0.064
    # camera off: a light emulator keeps real time even on a busy machine
    with AiboEnv("emulator://?seed=3&camera=off", control_period=period) as env:
        assert not env.robot.lockstep
        _, info = env.reset(seed=0)
        start = info["robot_time"]
        previous = start
        for k in range(6):
            if k == 3:
                time.sleep(0.25)  # a slow policy: the boundaries it missed are skipped
            _, _, _, _, info = env.step(np.zeros(4, np.float32))
            now = info["robot_time"]
            assert now - previous >= period - 0.015  # the clock estimate may wobble
            if k == 3:
                assert info["overrun_ms"] > 100 and now - previous > 3 * period
            phase = math.remainder(now - start, period)
            assert -0.015 < phase < 0.05  # woke at a boundary of the grid (plus scheduling)
            previous = now


def test_the_env_over_link_steps_exactly_as_over_the_robot_itself():
    from aibo_driver.link.server import LinkServer

    actions = [np.array(a, np.float32) for a in ([1, 0, 0.5, 0], [0.5, 0.3, -0.5, 0.2])] * 3
    runs = []
    with (
        connect(URL) as served,
        LinkServer(served, "tcp://127.0.0.1:0") as server,
        AiboEnv(server.url) as over_link,
        AiboEnv(URL) as direct,  # the same seed: the same room and experimenter
    ):
        for env in (over_link, direct):
            obs, info = env.reset(seed=0)
            run = [(obs, info["robot_time"], 0.0, info["dropped_frames"])]
            for action in actions:
                obs, reward, _, _, info = env.step(action)
                run.append((obs, info["robot_time"], reward, info["dropped_frames"]))
            runs.append(run)
    for link_step, direct_step in zip(*runs, strict=True):
        assert np.array_equal(link_step[0], direct_step[0])
        assert link_step[1:] == direct_step[1:]  # time, reward, and the frames the policy missed
    assert runs[0][-1][3] == 2  # three camera frames per 96 ms period; the policy sees the last

"""The paper's equations on hand-computed values.

SinusoidalLight: eqs 16-23 (light, perception, head move, clipping, phase). Reward: eqs 9-11.
Motivation: eqs 4-6 and the :class:`Motivation` windows, stepped by hand.
"""

from __future__ import annotations

import math

import pytest
import torch
from torch.testing import assert_close

from selfdev_torch.envs import SinusoidalLight
from selfdev_torch.motivation import Motivation, familiarity, predictability, stability, transition_key
from selfdev_torch.reward import Reward, r_inc, r_max, total_reward
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import ConfigError

SQRT3_2 = math.sqrt(3.0) / 2.0  # sin(pi/3) = cos(pi/6)


def close(actual, expected, atol=1e-5):
    assert_close(actual, torch.as_tensor(expected, dtype=actual.dtype), atol=atol, rtol=0.0)


# --------------------------------------------------------------------------------------------
# SinusoidalLight, eqs 16-23
# --------------------------------------------------------------------------------------------


def make_light(**overrides) -> SinusoidalLight:
    """K=20, L=10, beta=pi/2, delta=pi/6; pan in [-30, 20], tilt in [-15, 15]; |m| <= (5, 4)."""
    args = dict(
        K=20.0,
        L=10.0,
        beta=math.pi / 2,
        delta=math.pi / 6,
        pan_limits=[-30.0, 20.0],
        tilt_limits=[-15.0, 15.0],
        motor_limits=[[-5.0, 5.0], [-4.0, 4.0]],
        initial_head=(0.0, 0.0),
        initial_phase=0.0,
    )
    args.update(overrides)
    return SinusoidalLight(**args)


def reset(env: SinusoidalLight, agents: int, seed: int = 0) -> torch.Tensor:
    return env.reset(agents, AgentRNG.for_population(seed, agents).child("environment"), torch.device("cpu"))


def test_sensory_and_motor_ranges():
    env = make_light()
    # i_dpan = light_pan - h_pan spans [-K - max_pan, K - min_pan] = [-20 - 20, 20 + 30]
    # i_dtilt spans [-L - max_tilt, L - min_tilt] = [-10 - 15, 10 + 15]; h spans the head limits
    close(env.sensory_ranges, [[-40.0, 50.0], [-25.0, 25.0], [-30.0, 20.0], [-15.0, 15.0]])
    close(env.motor_ranges, [[-5.0, 5.0], [-4.0, 4.0]])


def test_reset_light_and_perception():
    env = make_light()
    s0 = reset(env, agents=2)
    # p(0) = 0: light = (20 sin 0, 10 sin(pi/2)) = (0, 10); head (0, 0); i = light - h (eqs 19-20)
    close(env.light(), [[0.0, 10.0], [0.0, 10.0]])
    close(s0, [[0.0, 10.0, 0.0, 0.0], [0.0, 10.0, 0.0, 0.0]])


def test_reset_from_other_head_and_phase():
    env = make_light(initial_head=(4.0, -3.0), initial_phase=math.pi / 6)
    s0 = reset(env, agents=1)
    # light = (20 * 0.5, 10 sin(2pi/3)) = (10, 8.660); i = (10 - 4, 8.660 + 3)
    close(s0, [[6.0, 10.0 * SQRT3_2 + 3.0, 4.0, -3.0]])


def test_step_moves_head_by_command_and_advances_phase():
    env = make_light()
    reset(env, agents=2)
    s1, truth = env.step(torch.tensor([[3.0, -2.0], [-1.0, 2.5]]))
    # eqs 21-22: h(1) = h(0) + m; eq 18: p(1) = pi/6 -> light = (20 * 0.5, 10 cos(pi/6)) = (10, 8.660)
    light_tilt = 10.0 * SQRT3_2
    close(
        s1,
        [
            [10.0 - 3.0, light_tilt + 2.0, 3.0, -2.0],
            [10.0 + 1.0, light_tilt - 2.5, -1.0, 2.5],
        ],
    )
    close(truth["light_pan"], [10.0, 10.0])
    close(truth["light_tilt"], [light_tilt, light_tilt])
    close(env.state_dict()["phase"], [math.pi / 6, math.pi / 6])
    # a second step adds the second command to the head reached
    s2, truth = env.step(torch.tensor([[1.0, 1.0], [0.0, -0.5]]))
    # p(2) = pi/3: light = (20 sin(pi/3), 10 sin(pi/3 + pi/2)) = (17.321, 5)
    pan = 20.0 * SQRT3_2
    close(s2, [[pan - 4.0, 5.0 + 1.0, 4.0, -1.0], [pan + 1.0, 5.0 - 2.0, -1.0, 2.0]])
    close(truth["light_pan"], [pan, pan])
    close(truth["light_tilt"], [5.0, 5.0])


def test_phase_advance_over_several_steps():
    env = make_light(initial_phase=1.0)
    reset(env, agents=1)
    for _ in range(5):
        s, truth = env.step(torch.zeros(1, 2))
    phase = 1.0 + 5 * math.pi / 6
    close(env.state_dict()["phase"], [phase])
    close(truth["light_pan"], [20.0 * math.sin(phase)])
    close(truth["light_tilt"], [10.0 * math.sin(phase + math.pi / 2)])
    close(s, [[20.0 * math.sin(phase), 10.0 * math.cos(phase), 0.0, 0.0]])


def test_beta_zero_puts_tilt_in_phase_with_pan():
    env = make_light(beta=0.0, delta=math.pi / 2)
    reset(env, agents=1)
    _, truth = env.step(torch.zeros(1, 2))  # p = pi/2: (K, L)
    close(truth["light_pan"], [20.0])
    close(truth["light_tilt"], [10.0])


def test_command_is_clipped_to_motor_range():
    env = make_light()
    reset(env, agents=2)
    s1, _ = env.step(torch.tensor([[12.0, -9.0], [-7.0, 0.5]]))
    # m clipped to ([-5, 5], [-4, 4]): (5, -4) and (-5, 0.5)
    light_tilt = 10.0 * SQRT3_2
    close(s1[:, 2:], [[5.0, -4.0], [-5.0, 0.5]])
    close(s1[:, :2], [[10.0 - 5.0, light_tilt + 4.0], [10.0 + 5.0, light_tilt - 0.5]])


def test_head_is_clipped_to_upper_limits():
    env = make_light(initial_head=(18.0, 13.0))
    reset(env, agents=2)
    s1, _ = env.step(torch.tensor([[5.0, 4.0], [1.0, 1.0]]))
    # eq 23: g = (23, 17) -> (20, 15); g = (19, 14) stays
    close(s1[:, 2:], [[20.0, 15.0], [19.0, 14.0]])
    light_tilt = 10.0 * SQRT3_2
    close(s1[:, :2], [[10.0 - 20.0, light_tilt - 15.0], [10.0 - 19.0, light_tilt - 14.0]])
    s2, _ = env.step(torch.tensor([[-5.0, -4.0], [3.0, -2.0]]))
    # from the clipped head: (20 - 5, 15 - 4) = (15, 11); (19 + 3 -> 20, 14 - 2)
    close(s2[:, 2:], [[15.0, 11.0], [20.0, 12.0]])


def test_head_is_clipped_to_lower_limits():
    env = make_light(initial_head=(-28.0, -13.0))
    reset(env, agents=1)
    s1, _ = env.step(torch.tensor([[-5.0, -4.0]]))  # g = (-33, -17) -> (-30, -15)
    close(s1[:, 2:], [[-30.0, -15.0]])
    # a command beyond the motor range is clipped first, then the head: (-30 + 5, -15 + 4)
    s2, _ = env.step(torch.tensor([[50.0, 50.0]]))
    close(s2[:, 2:], [[-25.0, -11.0]])


def test_random_phase_is_per_agent_and_in_range():
    env = make_light(random_phase=True)
    reset(env, agents=3, seed=5)
    phase = env.state_dict()["phase"]
    assert phase.shape == (3,)
    assert bool(((phase >= 0.0) & (phase < 2 * math.pi)).all())
    assert len(set(phase.tolist())) == 3
    single = make_light(random_phase=True)
    reset(single, agents=1, seed=6)
    assert torch.equal(single.state_dict()["phase"], phase[1:2])


def test_light_state_dict_round_trip():
    env = make_light()
    reset(env, agents=2)
    env.step(torch.tensor([[1.0, 2.0], [-3.0, 0.5]]))
    state = env.state_dict()
    other = make_light()
    reset(other, agents=2)
    other.load_state_dict(state)
    command = torch.tensor([[2.0, -1.0], [4.0, 4.0]])
    a, truth_a = env.step(command)
    b, truth_b = other.step(command)
    assert torch.equal(a, b)
    assert torch.equal(truth_a["light_pan"], truth_b["light_pan"])


def test_initial_head_outside_limits_is_a_config_error():
    with pytest.raises(ConfigError) as info:
        make_light(initial_head=(25.0, 0.0))
    assert info.value.key == "initial_head[0]"


# --------------------------------------------------------------------------------------------
# Reward, eqs 9-11
# --------------------------------------------------------------------------------------------


def test_r_max_is_the_value():
    value = torch.tensor([0.0, 0.25, 0.9])
    close(r_max(value), [0.0, 0.25, 0.9])


def test_r_inc_increase_decrease_and_equal():
    value = torch.tensor([0.5, 0.3, 0.3, 1.0])
    previous = torch.tensor([0.2, 0.6, 0.3, 0.0])
    # v(t) > v(t-1): the increase; v(t-1) >= v(t): 0 (both the decrease and the equal case)
    close(r_inc(value, previous), [0.3, 0.0, 0.0, 1.0])


ALPHA = [1.0, 2.0, 0.5, 0.0, 3.0, 1.0]
FUNCTIONS = ["inc", "max", "max", "inc", "max", "inc"]
VALUE = [0.6, 0.3, 0.8, 0.2, 0.5, 0.9]
PREVIOUS = [0.4, 0.9, 0.1, 0.7, 0.5, 0.9]
# inc P: 0.6 - 0.4 = 0.2; max F: 0.3; max s_idpan: 0.8; inc s_idtilt: 0 (0.2 < 0.7);
# max s_hpan: 0.5; inc s_htilt: 0 (equal). R = 1*0.2 + 2*0.3 + 0.5*0.8 + 0 + 3*0.5 + 1*0 = 2.7
EXPECTED_R = 2.7


def test_total_reward_mixed_inc_and_max():
    use_inc = torch.tensor([f == "inc" for f in FUNCTIONS])
    r = total_reward(torch.tensor(VALUE), torch.tensor(PREVIOUS), torch.tensor(ALPHA), use_inc)
    close(r, EXPECTED_R)


def test_reward_class_weighted_sum_over_batch_shapes():
    reward = Reward(alpha=ALPHA, functions=FUNCTIONS)
    assert reward.names == dict(
        P="inc", F="max", sigma_idpan="max", sigma_idtilt="inc", sigma_hpan="max", sigma_htilt="inc"
    )
    value = torch.tensor(VALUE).expand(2, 3, 6)
    previous = torch.tensor(PREVIOUS).expand(2, 3, 6).clone()
    previous[1, 2, 0] = 0.7  # P decreased there: its r_inc is 0, so R = 2.7 - 0.2
    r = reward(value, previous)
    expected = torch.full((2, 3), EXPECTED_R)
    expected[1, 2] = EXPECTED_R - 0.2
    close(r, expected)


def test_reward_default_functions_are_the_papers():
    reward = Reward(alpha=[1.0] * 6)
    assert reward.use_inc.tolist() == [True, True, False, False, False, False]
    value = torch.tensor([0.5, 0.5, 0.1, 0.2, 0.3, 0.4])
    previous = torch.tensor([0.4, 0.7, 0.9, 0.9, 0.9, 0.9])
    close(reward(value, previous), 0.1 + 0.0 + 0.1 + 0.2 + 0.3 + 0.4)


def test_reward_bad_arguments_are_config_errors():
    with pytest.raises(ConfigError) as info:
        Reward(alpha=[1.0] * 6, functions=["inc", "max", "min", "max", "max", "max"])
    assert info.value.key == "functions[2]"
    with pytest.raises(ConfigError) as info:
        Reward(alpha=[-1.0, 0, 0, 0, 0, 0])
    assert info.value.key == "alpha[0]"
    with pytest.raises(ConfigError) as info:
        Reward(alpha=[1.0] * 5)
    assert info.value.key == "alpha"


# --------------------------------------------------------------------------------------------
# Motivation, eqs 4-6
# --------------------------------------------------------------------------------------------


def test_predictability_eq4_with_error_scale():
    error = torch.tensor([0.0, 0.2, 0.7, 1.0])
    close(predictability(error), [1.0, 0.8, 0.3, 0.0])
    # divided by the scale and clipped: 0.2 / 0.5 = 0.4; 0.7 / 0.5 -> 1
    close(predictability(error, scale=0.5), [1.0, 0.6, 0.0, 0.0])


def test_familiarity_eq5_counts_key_in_window_over_T():
    window = torch.tensor([[3, -1, 3, 5], [-1, -1, -1, 8], [2, 2, 2, 2]])
    key = torch.tensor([3, 8, 7])
    # 2 of 4; 1 of 4 (empty -1 slots never match); 0 of 4
    close(familiarity(window, key), [0.5, 0.25, 0.0])


def test_stability_eq6_with_scale_and_clipping():
    value = torch.tensor([[0.5, 0.3, 0.9, 0.4]])
    mean = torch.tensor([[0.3, 0.5, 0.9, 0.0]])
    # |dev| = 0.2, 0.2, 0, 0.4
    close(stability(value, mean), [[0.8, 0.8, 1.0, 0.6]])
    # / 0.5 -> 0.4, 0.4, 0, 0.8
    close(stability(value, mean, scale=0.5), [[0.6, 0.6, 1.0, 0.2]])
    # / 0.25 -> 0.8, 0.8, 0, 1.6 (clipped to 1)
    close(stability(value, mean, scale=0.25), [[0.2, 0.2, 1.0, 0.0]])


def test_transition_key_digits_in_base_bins():
    sm_previous = torch.tensor([[0.05, 0.3, 0.5, 0.7, 0.95, 1.0]])
    sensory = torch.tensor([[0.1, 0.25, 0.65, -0.1]])
    # bins = 5: digits floor(5 v) clipped to [0, 4]: 0, 1, 2, 3, 4, 4 (1.0 clipped), 0, 1, 3, 0
    expected = (
        0 * 1 + 1 * 5 + 2 * 25 + 3 * 125 + 4 * 625 + 4 * 3125 + 0 * 5**6 + 1 * 5**7 + 3 * 5**8 + 0 * 5**9
    )
    key = transition_key(sm_previous, sensory, bins=5)
    assert key.dtype == torch.int64
    assert key.tolist() == [expected]


def test_transition_key_bins_two_and_one():
    sm_previous = torch.tensor([[0.2, 0.7, 0.2, 0.2, 0.2, 0.2], [0.2] * 6])
    sensory = torch.tensor([[0.2, 0.2, 0.2, 0.9], [0.2] * 4])
    # bins = 2: digit 1 at positions 1 and 9 -> 2 + 512; all zero -> 0
    assert transition_key(sm_previous, sensory, bins=2).tolist() == [2 + 512, 0]
    assert transition_key(sm_previous, sensory, bins=1).tolist() == [0, 0]


def hand_motivation(stability_window: int = 2) -> Motivation:
    """T_F = 3, two bins, T_sigma = 2 (unless given), sigma and P scales 0.5."""
    return Motivation(
        Reward(alpha=[1.0] * 6),
        familiarity_window=3,
        familiarity_bins=2,
        stability_window=stability_window,
        stability_scale=0.5,
        error_scale=0.5,
    )


# Hand-stepped sequence. Only i_dpan (a_t) varies in S; all other S values are 0.6.
# With two bins every S value (>= 0.5) is digit 1 and m = 0.2 is digit 0, m = 0.8 digit 1, so the
# transition key is one fixed key "old" except at step 5 where m = 0.8 ("new").
A_T = [0.6, 0.8, 0.7, 0.9, 0.5, 0.6, 0.6]  # a_0 .. a_6
M_T = [0.2, 0.2, 0.2, 0.2, 0.8, 0.2]  # m in SM(t-1) for t = 1 .. 6
ERRORS = [0.1, 0.3, 0.0, 0.6, 0.25, 0.05]
# P = 1 - min(e / 0.5, 1)
EXPECTED_P = [0.8, 0.4, 1.0, 0.0, 0.5, 0.9]
# F: count of the current key among the last 3 (current included) / 3:
# old; old old; old old old; old old old; (old old) new; (old) new old
EXPECTED_F = [1 / 3, 2 / 3, 1.0, 1.0, 1 / 3, 2 / 3]
# sigma_idpan: mean of the (up to 2) values before the current one, dev / 0.5, clipped
#  t=1: mean a0 = 0.6, |0.8 - 0.6| = 0.2 -> 0.6
#  t=2: mean (0.6 + 0.8) / 2 = 0.7, |0.7 - 0.7| = 0 -> 1
#  t=3: mean (0.8 + 0.7) / 2 = 0.75, |0.9 - 0.75| = 0.15 -> 0.7
#  t=4: mean (0.7 + 0.9) / 2 = 0.8, |0.5 - 0.8| = 0.3 -> 0.4
#  t=5: mean (0.9 + 0.5) / 2 = 0.7, |0.6 - 0.7| = 0.1 -> 0.8
#  t=6: mean (0.5 + 0.6) / 2 = 0.55, |0.6 - 0.55| = 0.05 -> 0.9
EXPECTED_SIGMA_IDPAN = [0.6, 1.0, 0.7, 0.4, 0.8, 0.9]


def sensory(a: float) -> torch.Tensor:
    return torch.tensor([[a, 0.6, 0.6, 0.6]])


def test_motivation_zero_is_P0_F0_sigma1():
    motivation = hand_motivation()
    motiv0 = motivation.reset(2, torch.full((2, 4), 0.3))
    close(motiv0, [[0.0, 0.0, 1.0, 1.0, 1.0, 1.0]] * 2)


def test_motivation_hand_stepped():
    motivation = hand_motivation()
    motivation.reset(1, sensory(A_T[0]))
    for t in range(1, 7):
        sm_previous = torch.cat([torch.tensor([[M_T[t - 1], 0.2]]), sensory(A_T[t - 1])], dim=-1)
        motiv = motivation.update(sm_previous, sensory(A_T[t]), torch.tensor([ERRORS[t - 1]]))
        expected = [EXPECTED_P[t - 1], EXPECTED_F[t - 1], EXPECTED_SIGMA_IDPAN[t - 1], 1.0, 1.0, 1.0]
        close(motiv, [expected])


def test_motivation_agents_have_their_own_windows():
    motivation = hand_motivation()
    s0 = torch.tensor([[0.6, 0.6, 0.6, 0.6], [0.2, 0.2, 0.2, 0.2]])
    motivation.reset(2, s0)
    # agent 0 repeats one transition; agent 1 makes a different one each time
    sm = torch.cat([torch.full((2, 2), 0.2), s0], dim=-1)
    s1 = torch.tensor([[0.6, 0.6, 0.6, 0.6], [0.7, 0.2, 0.2, 0.2]])
    m1 = motivation.update(sm, s1, torch.tensor([0.0, 0.5]))
    sm = torch.cat([torch.full((2, 2), 0.2), s1], dim=-1)
    s2 = torch.tensor([[0.6, 0.6, 0.6, 0.6], [0.7, 0.7, 0.2, 0.2]])
    m2 = motivation.update(sm, s2, torch.tensor([0.0, 0.5]))
    # agent 0: P = 1, F = 1/3 then 2/3, sigma = 1
    close(m1[0], [1.0, 1 / 3, 1.0, 1.0, 1.0, 1.0])
    close(m2[0], [1.0, 2 / 3, 1.0, 1.0, 1.0, 1.0])
    # agent 1: P = 0; F = 1/3 (new key each time);
    # t=1: i_dpan |0.7 - 0.2| / 0.5 -> 0; t=2: mean (0.2 + 0.7) / 2 = 0.45 -> |0.25| / 0.5 = 0.5,
    #      i_dtilt: mean 0.2 -> |0.5| / 0.5 -> 0
    close(m1[1], [0.0, 1 / 3, 0.0, 1.0, 1.0, 1.0])
    close(m2[1], [0.0, 1 / 3, 0.5, 0.0, 1.0, 1.0])


def test_stability_window_one_compares_with_previous_value():
    motivation = Motivation(Reward(alpha=[1.0] * 6), stability_window=1)
    motivation.reset(1, sensory(0.6))
    sm = torch.full((1, 6), 0.2)
    m1 = motivation.update(sm, sensory(0.8), torch.tensor([0.0]))
    m2 = motivation.update(sm, sensory(0.5), torch.tensor([0.0]))
    close(m1[:, 2], [0.8])  # 1 - |0.8 - 0.6|
    close(m2[:, 2], [0.7])  # 1 - |0.5 - 0.8|


def test_motivation_state_dict_round_trip():
    motivation = hand_motivation()
    motivation.reset(1, sensory(A_T[0]))
    sm = torch.cat([torch.tensor([[0.2, 0.2]]), sensory(A_T[0])], dim=-1)
    motivation.update(sm, sensory(A_T[1]), torch.tensor([0.1]))
    state = motivation.state_dict()
    other = hand_motivation()
    other.reset(1, sensory(0.1))
    other.load_state_dict(state)
    sm = torch.cat([torch.tensor([[0.2, 0.2]]), sensory(A_T[1])], dim=-1)
    a = motivation.update(sm, sensory(A_T[2]), torch.tensor([0.3]))
    b = other.update(sm, sensory(A_T[2]), torch.tensor([0.3]))
    assert torch.equal(a, b)
    close(a, [[EXPECTED_P[1], EXPECTED_F[1], EXPECTED_SIGMA_IDPAN[1], 1.0, 1.0, 1.0]])

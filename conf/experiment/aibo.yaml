# @package _global_
# Reproduces figs 10-13 (section 4): the AIBO ERS-210 in front of light patches, all motivations
# with the paper's weights (alpha = k = 1 for P, F, sigma_idpan, sigma_idtilt; 0 for head
# stability). Claims: the light-stability variables reach a plateau fast while P and F keep
# rising; the head tracks a light, oscillates around a local maximum and moves on to others.
# fig 13's "local light maxima" of the scene: LightScene.maxima().
#
# Measured (8 seeds x 3000 steps, defaults): P 0.973 -> 0.985, F 0.38 -> 0.63, sigma_i 0.96 ->
# 0.99 (first -> last quarter); the brightest point sits on one patch for long stretches while the
# head moves ~10-20 deg, and each agent holds 1-5 patches (mean 3.0) for >= 20 steps (a stricter
# count than README's and REPRODUCTION.md's "3-6 of the 7 maxima": those count every stay of >= 5
# steps within 5 deg of a true maximum, as fig 13 and analysis.find_maxima do); but the
# patch is held off-centre (|i_dpan| ~ 14 deg on average) and 3 agents in 8 spend over half the
# run pressed on a head limit. Commands drawn at random instead (all alpha = 0) visit more
# patches (5.6) and hold each for less time.
# Kept at the repo's defaults, horizon 1 and 4 familiarity bins; tried: actuation.horizon=2
# (3.1 patches, limits 13% of the time instead of 31%, but F stays at 0.05-0.10: no rise),
# motivation.familiarity_bins=8 (2.3 patches, F 0.25 -> 0.37), env.motor_limits of +-5 with 121
# candidates and motivation.stability_window=5 (these two with earlier, wider patches): none
# clearly better.
defaults:
  - override /env: light_scene
  - override /motivation: all

name: aibo
# The paper's run lasted 10 minutes. The ERS-210 sends a camera frame every 32 ms (31 Hz), but
# each step of the paper's loop also anticipates every candidate and trains three predictors on
# the robot's 200 MHz CPU, so we take 5 Hz, a step every 200 ms: 10 min = 600 s x 5 = 3000 steps.
steps: 3000

# @package _global_
# Reproduces figs 10-13 (section 4): the AIBO ERS-210 in front of light patches, all motivations
# with the paper's weights (alpha = k = 1 for P, F, sigma_idpan, sigma_idtilt; 0 for head
# stability). Claims: the light-stability variables reach a plateau fast while P and F keep
# rising; the head tracks a light, oscillates around a local maximum and moves on to others.
# fig 13's "local light maxima" of the scene: LightScene.maxima().
#
# Measured (8 seeds x 3000 steps, defaults): P 0.972 -> 0.991, F 0.34 -> 0.53, sigma_i 0.96 ->
# 0.99 (first -> last quarter); the brightest point sits on one patch for long stretches while the
# head's pan ranges over ~17 deg (median over stays of >= 20 steps), and each agent holds 2-4
# patches (mean 3.0) for >= 20 steps (a stricter count than README's and REPRODUCTION.md's "2-5
# of the 7 maxima": those count every stay of >= 5 steps within 5 deg of a true maximum, as
# fig 13 and analysis.find_maxima do); but the patch is held off-centre (|i_dpan| 17 deg on
# average over the second half, median 20), and no agent in 8 spends over half the run pressed
# on a head limit (within 1 deg of a pan or tilt limit: 24% of the run on average, 45% at most).
# Measured before the current defaults (actuation.reachable, the ring memory of
# predictor.replace=oldest), not rerun since: commands drawn at random instead (all alpha = 0)
# visited more patches (5.6) and held each for less time.
# Kept at the repo's defaults, horizon 1 and 4 familiarity bins; tried under those earlier
# defaults: actuation.horizon=2 (3.1 patches, limits 13% of the time instead of 31%, but F stays
# at 0.05-0.10: no rise), motivation.familiarity_bins=8 (2.3 patches, F 0.25 -> 0.37),
# env.motor_limits of +-5 with 121 candidates and motivation.stability_window=5 (these two with
# earlier, wider patches): none clearly better.
defaults:
  - override /env: light_scene
  - override /motivation: all

name: aibo
# The paper's run lasted 10 minutes. The ERS-210 sends a camera frame every 32 ms (31 Hz), but
# each step of the paper's loop also anticipates every candidate and trains three predictors on
# the robot's 200 MHz CPU, so we take 5 Hz, a step every 200 ms: 10 min = 600 s x 5 = 3000 steps.
steps: 3000

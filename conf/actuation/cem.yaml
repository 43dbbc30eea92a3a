# The cross-entropy method (mbrl-lib's CEMOptimizer) instead of a fixed grid (section 2.5's
# "techniques taken from the reinforcement learning literature"); see actuation.CEM. Measured
# against the grid at this budget in docs/planners.md: the same verdicts on 15 of 18 checks, but
# no draw is exactly "no move", so under head_stability the head never stops (0/16 agents).
_target_: selfdev_torch.actuation.CEM
candidates: 16        # commands drawn per iteration (mbrl-lib's population_size)
elites: 4             # the best drawn that refit the mean and variance (mbrl-lib: elite_ratio 0.1 of 500).
                      # On a quadratic reward with 256 random optima (tests/test_cem.py's), mean shortfall
                      # from the optimum at this budget: 0.0098 with 4 elites, 0.0080 with 2, 0.0046 for
                      # the 7 x 7 grid; 32 x 5 draws: 0.0018. Kept at a quarter, not tuned in closed loop.
iterations: 3         # refits per step: 16 x 3 = 48 anticipations a step, the grid's 49 (the same budget)
initial_std: 0.25     # first standard deviation, in units of the motor range: 1.5 deg of +-3 (mbrl-lib's
                      # initial variance (upper - lower)^2 / 16; more is narrowed to this at the middle)
momentum: 0.1         # share of the old mean and variance kept at each refit (mbrl-lib's alpha, PETS 0.1)
plan: first           # first: only the command executed now is searched; the T - 1 anticipated commands
                      # after it are Πm's predictions, as in the paper's eq 15 and the grid.
                      # sequence: T commands are searched, the planned ones replacing Πm's predictions in
                      # the rollout (mbrl-lib's trajectory optimisation); only the first is executed and the
                      # plan is made anew each step. The two are the same at horizon 1.
first_draw: normal    # the first iteration's draws: normal (the truncated normal above, mbrl-lib's start) or
                      # uniform (random shooting over the motor range, which the later iterations refine).
                      # Predictability preset, elman, seeds 5000-6000 x 8, 1500 steps: at most 20% of the
                      # second half at a limit / 10-90% of the run at pan > 0: normal 16/16 / 11/16, uniform
                      # 15/16 / 10/16, the preset's grid 15/16 / 14/16. normal on seeds 5000-12000 (64 agents):
                      # 64/64 / 46/64 (grid 58/64 / 54/64); docs/comparison/online_training.md
horizon: 1            # T of eq 15: anticipated steps
reachable: true       # clip the command executed now to the head's reach, as the grid does

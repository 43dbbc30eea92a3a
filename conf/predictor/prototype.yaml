# The paper's prototype-based predictor (section 2.4), the one behind its figures.
_target_: selfdev_torch.predictors.Prototype
_partial_: true       # the agent fills in agents, in/out dims, random stream and device
capacity: 1000        # prototypes kept per agent and device. With replace=oldest the memory is the last
                      # `capacity` pairs: 500 (4 light periods) tracked more loosely than 1000 at 1000 steps
                      # (std(i_dpan)/std(light_pan) 0.25 against 0.15 over 8 agents)
k: 3                  # nearest prototypes combined (inverse-distance weights)
every: 1              # a new prototype is learned every this many steps
rate: 0.5             # between insertions, the nearest target moves this far toward the observed one
ridge: null           # null: weighted mean of the k nearest; a number: local linear fit (slope penalty)
replace: oldest       # once full, a new prototype replaces the oldest (a ring of the last `capacity` pairs)
                      # or, with nearest, the stored one closest to it. nearest lets one prototype at a
                      # head limit be overwritten every step, so the memory there holds only the command
                      # just taken: light_stability, 32 agents x 3000 steps, tracked on 28/32 agents with
                      # nearest and 32/32 with oldest; see docs/robustness.md

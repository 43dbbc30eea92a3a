# The paper's prototype-based predictor (section 2.4), the one behind its figures.
_target_: selfdev_torch.predictors.Prototype
_partial_: true       # the agent fills in agents, in/out dims, random stream and device
capacity: 500         # prototypes kept per agent and device
k: 3                  # nearest prototypes combined (inverse-distance weights)
every: 1              # a new prototype is learned every this many steps
rate: 0.5             # between insertions, the nearest target moves this far toward the observed one
ridge: null           # null: weighted mean of the k nearest; a number: local linear fit (slope penalty)
replace: nearest      # once full, a new prototype replaces: nearest (the stored one closest to it) or oldest

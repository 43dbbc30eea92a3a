# The noisy TV (docs/curiosity.md): the paper's sinusoidal light, plus a brighter distractor
# drawn at a new uniform random position every step (each agent's own stream) in the box below.
# The head perceives whichever is brightest in its view: the distractor when it lies within
# `view` of the head's direction, else the light. Its box lies beyond the light's path
# (pan |K| = 40), inside the head's pan range [-90, 90]: a head that turns past pan ~30 starts
# seeing it, one that tracks the light sees it only near the light's right extreme.
defaults:
  - sinusoidal_light     # the light, the head and their limits as in the paper
  - _self_
_target_: selfdev_torch.envs.NoisyTV
distractor_pan: [50.0, 90.0]    # world pan of the distractor [min, max], degrees: the head's right third
distractor_tilt: [-20.0, 20.0]  # world tilt [min, max], degrees: the light's tilt range (L = 20)
view: [20.0, 20.0]              # half-widths of the head's view (pan, tilt), degrees

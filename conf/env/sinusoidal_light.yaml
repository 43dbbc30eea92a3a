# The paper's simulated light (section 3.1, eqs 16-23). Units: degrees and radians.
# The paper gives no numbers; these make one light period 126 steps, so a 1000-step run
# (figs 3, 5, 7, 9) shows about 8 periods, with L < K as the paper requires.
_target_: selfdev_torch.envs.SinusoidalLight
K: 40.0                      # pan amplitude of the light, degrees (eq 16)
L: 20.0                      # tilt amplitude, degrees (eq 17); L < K
beta: 1.5707963267948966     # tilt phase offset, radians (eq 17): pi/2 makes the path an ellipse
delta: 0.05                  # phase step per time step, radians (eq 18): light speed <= K*delta = 2 deg/step
pan_limits: [-90.0, 90.0]    # head pan [min, max], degrees (eq 23); wider than the light's path
tilt_limits: [-45.0, 45.0]   # head tilt [min, max], degrees
motor_limits:                # relative command range m_dpan, m_dtilt [min, max], degrees/step (eq 2);
  - [-3.0, 3.0]              #   above the light's top speed (2 deg/step pan, 1 tilt): the head can catch it
  - [-3.0, 3.0]
initial_head: [0.0, 0.0]     # h_pan, h_tilt at t = 0, degrees
initial_phase: 0.0           # p(0), radians (eq 18)
random_phase: false          # true: draw p(0) uniformly per agent from its own stream

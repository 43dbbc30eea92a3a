# The scene of the paper's robot experiment (section 4, figs 10-13): an AIBO ERS-210 head in front
# of a static "uncontrolled office setting": light patches on a dim textured background.
# Units: degrees; pan grows to the right, tilt upwards. The paper gives no scene: this one is ours.
_target_: selfdev_torch.envs.LightScene
# Light patches: Gaussian blobs in angle, added to the background. At the start (head at [0, 0],
# view pan +-28.8, tilt +-23.9) only the first is in view; the others lie up to 70 deg away, all
# within the head's reach (a patch is centred in the image when the head points at it). A patch
# outshines the background up to about 7 deg from its centre, so it enters the picture a little
# before its centre does. Intensities differ, rising to the right (as the paper's robot
# drifted towards higher pan values, finding "a higher local maximum").
positions:                   # [pan, tilt] centre of each patch, degrees
  - [12.0, 6.0]              #   a desk lamp, in the initial view
  - [40.0, -8.0]             #   just right of the initial view
  - [66.0, 16.0]             #   the brightest, far right (a window)
  - [-36.0, 14.0]            #   left of the initial view
  - [-70.0, -22.0]           #   far left, low
  - [18.0, -46.0]            #   below the initial view
  - [-12.0, 34.0]            #   above the initial view (tilt limit 43)
intensities: [0.5, 0.7, 1.0, 0.6, 0.8, 0.45, 0.55]   # peak of each patch, above the background
widths: [3.0, 3.5, 4.0, 3.5, 3.5, 3.0, 3.0]          # Gaussian standard deviation of each patch, degrees
# (narrow on purpose: with widths 4-6 the glow of a patch just outside the view pins the brightest
# pixel to the image edge, where i stays still while the head moves; over 16 seeds x 3000 steps of
# experiment=aibo these widths raised the patches held >= 20 steps from 2.4 to 2.7 per agent and
# cut the time spent pressing on a head limit from 39% to 27%: modest gains, of the order of
# the spread between seeds)
background: 0.2              # mean intensity of the background (patches peak at 0.65-1.2 in all)
background_contrast: 0.2     # std of the background texture relative to its mean: 0.2 +- 0.04, range ~0.08-0.32
background_scale: 20.0       # texture wavelengths 20-60 deg: smooth, a few bumps per field of view
scene_seed: 0                # seed of the texture alone: the same scene for every agent and run seed
image: null                  # a panorama file instead of patches: see light_scene_image.yaml
# The camera: the AIBO ERS-210's published field of view, and its lowest image resolution
# (the CCD gives 176x144, with 88x72 and 44x36 layers): 1.31 deg x 1.33 deg per pixel.
fov: [57.6, 47.8]            # [width, height] of the field of view, degrees
resolution: [44, 36]         # [width, height] of the image, pixels (i is quantised to one pixel)
# The head: the published ERS-210 joint ranges of head pan and head tilt.
pan_limits: [-89.6, 89.6]    # head pan [min, max], degrees
tilt_limits: [-82.0, 43.0]   # head tilt [min, max], degrees
# Relative command range (eq 2), degrees/step. 3 deg/step is 15 deg/s at the 5 Hz of aibo.yaml:
# crossing the pan range takes a minute. With the default 7x7 grid (actuation/grid.yaml) the
# candidates step by 1 deg, finer than a pixel (1.31 deg), so the head can centre a light to the
# pixel (docs/architecture.md, "Choices that decide the dynamics": the command set must resolve
# what the perception resolves).
motor_limits:                # [[min, max] pan, [min, max] tilt], degrees/step
  - [-3.0, 3.0]              # m_dpan [min, max]
  - [-3.0, 3.0]              # m_dtilt [min, max]
initial_head: [0.0, 0.0]     # true [pan, tilt] of the head at t = 0, degrees
# Noise (section 4: the head measure "is not completely accurate" and the executed move "can be
# rather noisy"; the paper gives no levels, these are ours). Each agent draws from its own stream.
sensor_noise: 0.5            # std of the measured head position h (true head + N(0, s^2)), degrees
motor_noise: 0.3             # std of the executed move, degrees/step: move = m (1 + r n1) + s n2
motor_noise_relative: 0.2    # r above: std of the executed move as a fraction of the command
pixel_noise: 0.01            # std of each pixel's intensity (camera noise; ~2.5 grey levels of 255)

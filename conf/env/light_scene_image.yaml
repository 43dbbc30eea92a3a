# The robot's scene as a photograph: a grayscale panorama instead of light patches (section 4).
# Put the head in front of any image: env=light_scene_image env.image=path/to/photo.png
# env.image_pan=[min,max] env.image_tilt=[min,max]. Camera, head limits, motor range and noise
# are those of light_scene.yaml.
defaults:
  - light_scene              # every other key, with its comment
  - _self_
positions: null              # no light patches: the image is the whole scene
intensities: null            #   (patch intensities: unused with an image)
widths: null                 #   (patch widths: unused with an image)
# The shipped test panorama: light_scene.yaml's patches and background rendered as an 8-bit
# photograph at 2 deg per pixel, 120x90 pixels (written by scripts/make_panorama.py). A relative
# path is looked up from the working directory, then from conf/. Grayscale (a colour image is
# converted to luminance), sampled bilinearly; beyond its edges the border pixels continue.
# background, background_contrast, background_scale and scene_seed are unused with an image.
image: env/scenes/office.png  # the panorama file (path: see above)
image_pan: [-120.0, 120.0]   # world pan of the image's left and right edges, degrees
image_tilt: [-110.0, 70.0]   # world tilt of its bottom and top edges, degrees (top row = highest tilt)

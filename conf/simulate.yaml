# python -m nerf_lab.tools.simulate scene=<name> out=<dir> [format=llff|colmap|nerfstudio]   (any scene.* key can be overridden)
# python -m nerf_lab.tools.simulate contact_sheet=docs/scenes.png   (one view of every conf/scene/*.yaml)
defaults:
  - scene: default
  - _self_

out: null            # required unless contact_sheet is given
# the layout written: blender (transforms_*.json + RGBA PNGs), or a real capture's, with the scene's exact
# cameras (for testing the readers): llff (poses_bounds.npy + images/), colmap (sparse/0 + images/),
# nerfstudio (transforms.json + images/); the train and test views, blended onto the background
format: blender
contact_sheet: null  # path of a PNG contact sheet of every scene in conf/scene/
progress: true

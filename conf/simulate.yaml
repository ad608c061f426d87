# python -m nerf_lab.simulate scene=<name> out=<dir>          (any scene.* key can be overridden)
# python -m nerf_lab.simulate contact_sheet=docs/scenes.png   (one view of every conf/scene/*.yaml)
defaults:
  - scene: default
  - _self_

out: null            # required unless contact_sheet is given
contact_sheet: null  # path of a PNG contact sheet of every scene in conf/scene/
progress: true

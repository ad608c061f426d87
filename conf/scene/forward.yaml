# The default scene seen as a forward-facing capture (as LLFF's are): the cameras on a 40° arc of azimuth and
# 5-20° of elevation, all facing one way. Written in LLFF's layout (python -m nerf_lab.tools.simulate scene=forward
# out=<dir> format=llff) it is read as forward-facing and trains in NDC (data=llff).
name: forward
description: the default scene's primitives, the cameras on a 40-degree arc facing one way
seed: 0
effects: [lambert]
ambient: 0.3
background: [1.0, 1.0, 1.0]
objects:
  - type: sphere
    name: red_sphere
    position: [0.35, 0.35, 0.15]
    radius: 0.6
    material: {albedo: [0.9, 0.1, 0.1]}
  - type: box
    name: green_box
    position: [-0.4, -0.3, -0.15]
    rotation: [0.0, 0.0, 25.0]
    size: [0.75, 0.75, 0.75]
    material: {albedo: [0.1, 0.8, 0.15]}
  - type: cylinder
    name: blue_cylinder
    position: [0.25, -0.55, -0.05]
    radius: 0.3
    height: 1.0
    material: {albedo: [0.1, 0.2, 0.9]}
lights:
  - type: directional
    direction: [0.6, 0.35, 0.75]
    intensity: 0.7
cameras:
  views: {train: 50, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [5.0, 20.0]
  azimuth_deg: [10.0, 50.0]
  camera_angle_x: 0.6911112070083618
  resolution: [64, 64]
  target: [0.0, 0.0, 0.0]

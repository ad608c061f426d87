# The embedded default scene that `python train.py` trains on: Lambert-only, three saturated primitives
# that occlude each other, white background, 64x64, Blender's camera_angle_x. Learnable on a CPU.
name: default
description: red sphere, green box, blue cylinder on nothing; one sun + ambient, Lambert only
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
  views: {train: 100, val: 4, test: 20}
  radius: 4.0
  elevation_deg: [15.0, 60.0]
  camera_angle_x: 0.6911112070083618
  resolution: [64, 64]
  target: [0.0, 0.0, 0.0]

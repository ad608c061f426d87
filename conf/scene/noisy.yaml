# The default geometry with seeded Gaussian sensor noise on the RGB (not the alpha).
name: noisy
description: the default primitives with sensor noise (std 0.03)
seed: 5
effects: [lambert, noise]
noise: {std: 0.03}
ambient: 0.3
background: [1.0, 1.0, 1.0]
objects:
  - {type: sphere, name: red_sphere, position: [0.35, 0.35, 0.15], radius: 0.6, material: {albedo: [0.9, 0.1, 0.1]}}
  - {type: box, name: green_box, position: [-0.4, -0.3, -0.15], rotation: [0.0, 0.0, 25.0], size: [0.75, 0.75, 0.75], material: {albedo: [0.1, 0.8, 0.15]}}
  - {type: cylinder, name: blue_cylinder, position: [0.25, -0.55, -0.05], radius: 0.3, height: 1.0, material: {albedo: [0.1, 0.2, 0.9]}}
lights:
  - {type: directional, direction: [0.6, 0.35, 0.75], intensity: 0.7}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [15.0, 60.0]
  resolution: [64, 64]

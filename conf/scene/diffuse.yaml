# Lambert only, two lights (a sun and a warm point light), a grey ambient; no view dependence.
name: diffuse
description: four matte primitives lit by a sun and a point light
seed: 1
effects: [lambert]
ambient: 0.2
background: [1.0, 1.0, 1.0]
objects:
  - {type: sphere, name: orange_sphere, position: [0.45, 0.3, 0.0], radius: 0.45, material: {albedo: [0.95, 0.55, 0.1]}}
  - {type: box, name: grey_box, position: [-0.45, 0.25, -0.2], rotation: [0.0, 0.0, 40.0], size: [0.6, 0.6, 0.6], material: {albedo: [0.6, 0.6, 0.6]}}
  - {type: cylinder, name: teal_cylinder, position: [-0.1, -0.5, 0.0], rotation: [90.0, 0.0, 0.0], radius: 0.25, height: 0.8, material: {albedo: [0.1, 0.7, 0.7]}}
  - {type: sphere, name: purple_sphere, position: [0.1, 0.0, 0.55], radius: 0.25, material: {albedo: [0.6, 0.2, 0.8]}}
lights:
  - {type: directional, direction: [-0.4, 0.5, 0.8], intensity: 0.6}
  - {type: point, position: [2.0, -1.5, 1.5], color: [1.0, 0.9, 0.7], intensity: 4.0}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [10.0, 60.0]
  camera_angle_x: 0.6911112070083618
  resolution: [64, 64]

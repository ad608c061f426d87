# Hard shadows from a sun onto a finite ground plane (the plane is clipped to `size`, so near/far are finite).
name: shadowed
description: a sphere, a box and a cylinder casting shadows on a 3x3 ground plane
seed: 3
effects: [lambert, shadows]
ambient: 0.25
background: [1.0, 1.0, 1.0]
objects:
  - {type: plane, name: ground, position: [0.0, 0.0, -0.5], size: [3.0, 3.0], material: {albedo: [0.85, 0.85, 0.8]}}
  - {type: sphere, name: red_sphere, position: [0.4, 0.3, 0.0], radius: 0.4, material: {albedo: [0.9, 0.15, 0.1]}}
  - {type: box, name: yellow_box, position: [-0.5, 0.1, -0.2], rotation: [0.0, 0.0, 30.0], size: [0.5, 0.5, 0.6], material: {albedo: [0.9, 0.8, 0.1]}}
  - {type: cylinder, name: blue_cylinder, position: [0.1, -0.6, -0.1], radius: 0.2, height: 0.8, material: {albedo: [0.1, 0.3, 0.9]}}
lights:
  - {type: directional, direction: [-0.7, 0.5, 0.55], intensity: 0.8}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.5
  elevation_deg: [20.0, 60.0]
  resolution: [64, 64]

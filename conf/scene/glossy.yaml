# Blinn-Phong highlights: view-dependent, so a NeRF on this scene needs use_viewdirs.
name: glossy
description: three shiny spheres of rising shininess and a matte box
seed: 2
effects: [lambert, specular]
ambient: 0.2
background: [1.0, 1.0, 1.0]
objects:
  - {type: sphere, name: red_glossy, position: [0.5, 0.4, 0.0], radius: 0.4, material: {albedo: [0.8, 0.1, 0.1], specular: 0.6, shininess: 16}}
  - {type: sphere, name: green_glossy, position: [-0.5, 0.4, 0.0], radius: 0.4, material: {albedo: [0.1, 0.7, 0.2], specular: 0.8, shininess: 64}}
  - {type: sphere, name: blue_glossy, position: [0.0, -0.5, 0.0], radius: 0.4, material: {albedo: [0.1, 0.2, 0.8], specular: 1.0, shininess: 256}}
  - {type: box, name: white_box, position: [0.0, 0.0, -0.55], size: [1.8, 1.8, 0.2], material: {albedo: [0.85, 0.85, 0.85]}}
lights:
  - {type: directional, direction: [0.5, -0.3, 0.8], intensity: 0.8}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [15.0, 60.0]
  resolution: [64, 64]

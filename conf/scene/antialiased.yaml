# Stratified, seeded supersampling (3x3 per pixel): soft edges with fractional alpha.
name: antialiased
description: thin and slanted primitives that alias without supersampling
seed: 6
effects: [lambert, antialiasing]
antialiasing: {samples: 9}
ambient: 0.3
background: [1.0, 1.0, 1.0]
objects:
  - {type: box, name: slanted_bar, position: [0.0, 0.0, 0.0], rotation: [20.0, 35.0, 10.0], size: [1.8, 0.12, 0.12], material: {albedo: [0.9, 0.2, 0.1]}}
  - {type: cylinder, name: thin_pole, position: [0.4, -0.3, 0.0], rotation: [0.0, 25.0, 0.0], radius: 0.05, height: 1.6, material: {albedo: [0.1, 0.3, 0.9]}}
  - {type: sphere, name: ball, position: [-0.4, 0.4, 0.2], radius: 0.35, material: {albedo: [0.2, 0.8, 0.2]}}
lights:
  - {type: directional, direction: [0.5, 0.4, 0.8], intensity: 0.7}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [15.0, 60.0]
  resolution: [64, 64]

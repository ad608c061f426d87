# Alpha-composited translucent surfaces front to back; transparent background (fractional alpha in the PNGs).
name: translucent
description: a half-transparent sphere and pane in front of opaque primitives, transparent background
seed: 4
effects: [lambert, translucency]
ambient: 0.3
background: transparent
objects:
  - {type: sphere, name: glass_sphere, position: [0.3, 0.3, 0.1], radius: 0.55, material: {albedo: [0.3, 0.6, 1.0], opacity: 0.4}}
  - {type: box, name: red_box, position: [0.3, 0.3, 0.1], size: [0.45, 0.45, 0.45], material: {albedo: [0.9, 0.1, 0.1]}}
  - {type: plane, name: amber_pane, position: [-0.5, -0.4, 0.0], rotation: [90.0, 0.0, 45.0], size: [0.9, 0.9], material: {albedo: [1.0, 0.7, 0.1], opacity: 0.5}}
  - {type: cylinder, name: green_cylinder, position: [-0.6, 0.4, -0.1], radius: 0.25, height: 0.9, material: {albedo: [0.1, 0.8, 0.2]}}
lights:
  - {type: directional, direction: [0.5, 0.4, 0.8], intensity: 0.7}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [15.0, 60.0]
  resolution: [64, 64]

# Every effect at once (the benchmark's last row): shadows on a ground plane, highlights, a translucent
# sphere, supersampling, sensor noise and a smoke blob.
name: everything
description: all seven effects in one scene
seed: 8
effects: [lambert, specular, shadows, translucency, antialiasing, noise, volume]
antialiasing: {samples: 4}
noise: {std: 0.02}
volume: {steps: 32}
ambient: 0.25
background: [1.0, 1.0, 1.0]
objects:
  - {type: plane, name: ground, position: [0.0, 0.0, -0.5], size: [3.0, 3.0], material: {albedo: [0.8, 0.8, 0.8]}}
  - {type: sphere, name: shiny_red, position: [0.45, 0.3, 0.0], radius: 0.4, material: {albedo: [0.9, 0.1, 0.1], specular: 0.7, shininess: 64}}
  - {type: sphere, name: glass, position: [-0.4, -0.35, 0.0], radius: 0.4, material: {albedo: [0.3, 0.6, 1.0], opacity: 0.4}}
  - {type: box, name: green_box, position: [-0.45, 0.5, -0.25], rotation: [0.0, 0.0, 30.0], size: [0.5, 0.5, 0.5], material: {albedo: [0.1, 0.8, 0.2]}}
lights:
  - {type: directional, direction: [-0.7, 0.5, 0.55], intensity: 0.8}
media:
  - {type: gaussian, center: [0.3, -0.4, 0.35], sigma: 0.2, density: 6.0, color: [0.6, 0.6, 0.65]}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.5
  elevation_deg: [20.0, 60.0]
  resolution: [64, 64]

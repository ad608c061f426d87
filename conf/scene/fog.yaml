# Participating media (emission-absorption, closed-form optical depth): a Gaussian smoke blob, a thin
# uniform slab and a faint fog filling the bounding sphere, composited with opaque surfaces.
name: fog
description: primitives in faint fog, a grey smoke blob and a thin orange slab
seed: 7
effects: [lambert, volume]
volume: {steps: 64}
ambient: 0.3
background: [1.0, 1.0, 1.0]
objects:
  - {type: sphere, name: red_sphere, position: [0.45, 0.35, 0.0], radius: 0.4, material: {albedo: [0.9, 0.1, 0.1]}}
  - {type: box, name: blue_box, position: [-0.45, -0.3, -0.2], rotation: [0.0, 0.0, 20.0], size: [0.6, 0.6, 0.6], material: {albedo: [0.1, 0.3, 0.9]}}
lights:
  - {type: directional, direction: [0.5, 0.4, 0.8], intensity: 0.7}
media:
  - {type: gaussian, center: [-0.2, 0.45, 0.25], sigma: 0.25, density: 6.0, color: [0.5, 0.5, 0.55]}
  - {type: slab, center: [0.0, 0.0, -0.6], axis: z, thickness: 0.15, extent: [2.0, 2.0], density: 4.0, color: [1.0, 0.6, 0.2]}
  - {type: fog, density: 0.1, color: [0.9, 0.9, 0.95]}
cameras:
  views: {train: 60, val: 4, test: 10}
  radius: 4.0
  elevation_deg: [15.0, 60.0]
  resolution: [64, 64]

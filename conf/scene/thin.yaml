# A mostly empty scene: a dark microphone-like object (a small sphere on a thin stand) covering a few
# percent of each view on a white background, like the NeRF synthetic mic or ficus. The scene on which
# a preset that only ever saw the default scene falls into the empty-scene collapse (docs/startup.md: Start-up).
name: thin
description: a small dark sphere on a thin stand, white background; ~4% of the pixels are the object
seed: 0
effects: [lambert]
ambient: 0.3
background: [1.0, 1.0, 1.0]
objects:
  - type: sphere
    name: head
    position: [0.0, 0.0, 0.45]
    radius: 0.28
    material: {albedo: [0.25, 0.25, 0.28]}
  - type: cylinder
    name: stand
    position: [0.0, 0.0, -0.3]
    radius: 0.05
    height: 1.2
    material: {albedo: [0.15, 0.15, 0.15]}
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

# A 360° capture's kind of scene: the default scene's primitives in the middle of a room whose walls (eight
# coloured panels, 10 units away) and checkered floor surround the orbit, under a sky: everything the cameras
# see is scene, out to 14 units, and most of it beyond the cameras' own radius of 4. Written as COLMAP data
# (python -m nerf_lab.tools.simulate scene=room out=<dir> format=colmap) it trains as an unbounded 360° capture.
name: room
description: the default primitives inside a room of coloured walls and a checkered floor
seed: 0
effects: [lambert]
ambient: 0.35
background: [0.55, 0.7, 0.9]
objects:
  - {type: sphere, name: red_sphere, position: [0.35, 0.35, 0.15], radius: 0.6, material: {albedo: [0.9, 0.1, 0.1]}}
  - {type: box, name: green_box, position: [-0.4, -0.3, -0.15], rotation: [0.0, 0.0, 25.0], size: [0.75, 0.75, 0.75], material: {albedo: [0.1, 0.8, 0.15]}}
  - {type: cylinder, name: blue_cylinder, position: [0.25, -0.55, -0.05], radius: 0.3, height: 1.0, material: {albedo: [0.1, 0.2, 0.9]}}
  - {type: plane, name: wall_x+_0, position: [10.0, -5.0, 2.8], rotation: [0.0, 90.0, 0.0], size: [8.0, 10.0], material: {albedo: [0.85, 0.35, 0.3]}}
  - {type: plane, name: wall_x+_1, position: [10.0, 5.0, 2.8], rotation: [0.0, 90.0, 0.0], size: [8.0, 10.0], material: {albedo: [0.95, 0.8, 0.3]}}
  - {type: plane, name: wall_x-_2, position: [-10.0, -5.0, 2.8], rotation: [0.0, 90.0, 0.0], size: [8.0, 10.0], material: {albedo: [0.3, 0.75, 0.4]}}
  - {type: plane, name: wall_x-_3, position: [-10.0, 5.0, 2.8], rotation: [0.0, 90.0, 0.0], size: [8.0, 10.0], material: {albedo: [0.3, 0.5, 0.9]}}
  - {type: plane, name: wall_y+_4, position: [-5.0, 10.0, 2.8], rotation: [90.0, 0.0, 0.0], size: [10.0, 8.0], material: {albedo: [0.75, 0.4, 0.85]}}
  - {type: plane, name: wall_y+_5, position: [5.0, 10.0, 2.8], rotation: [90.0, 0.0, 0.0], size: [10.0, 8.0], material: {albedo: [0.9, 0.6, 0.4]}}
  - {type: plane, name: wall_y-_6, position: [-5.0, -10.0, 2.8], rotation: [90.0, 0.0, 0.0], size: [10.0, 8.0], material: {albedo: [0.4, 0.85, 0.85]}}
  - {type: plane, name: wall_y-_7, position: [5.0, -10.0, 2.8], rotation: [90.0, 0.0, 0.0], size: [10.0, 8.0], material: {albedo: [0.6, 0.6, 0.6]}}
  - {type: plane, name: floor_00, position: [-5.0, -5.0, -1.2], size: [10.0, 10.0], material: {albedo: [0.85, 0.85, 0.8]}}
  - {type: plane, name: floor_01, position: [-5.0, 5.0, -1.2], size: [10.0, 10.0], material: {albedo: [0.35, 0.35, 0.4]}}
  - {type: plane, name: floor_10, position: [5.0, -5.0, -1.2], size: [10.0, 10.0], material: {albedo: [0.35, 0.35, 0.4]}}
  - {type: plane, name: floor_11, position: [5.0, 5.0, -1.2], size: [10.0, 10.0], material: {albedo: [0.85, 0.85, 0.8]}}
lights:
  - type: directional
    direction: [0.6, 0.35, 0.75]
    intensity: 0.6
cameras:
  views: {train: 100, val: 4, test: 20}
  radius: 4.0
  elevation_deg: [5.0, 35.0]
  camera_angle_x: 0.6911112070083618
  resolution: [64, 64]
  target: [0.0, 0.0, 0.0]

# A crowd in a 20 x 20 m hall: 6 robots driving circles (two rows of three) with mobile's drifting odometry,
# 16-20 pedestrians and 20-28 cones. Sensor noise, range, FOV, detection, clutter and drift are drawn as in
# mobile; the people and cones are counted anew.
name: crowd
description: 6 robots on circles in a 20 x 20 m hall, 16-20 people, 20-28 cones
extends: mobile
scenario:
  arena: {width: 20.0, height: 20.0, margin: 0.5}
  robots:
    - name: r0
      path: {kind: circle, center: [-6.0, -4.5], radius: 2.5, speed: 0.4, clockwise: false, phase: 0.0}
      sensor: {heading_offset_deg: 45.0}
    - name: r1
      path: {kind: circle, center: [0.0, -4.5], radius: 2.5, speed: 0.45, clockwise: true, phase: 3.1416}
      sensor: {heading_offset_deg: -45.0}
    - name: r2
      path: {kind: circle, center: [6.0, -4.5], radius: 2.5, speed: 0.35, clockwise: false, phase: -1.5708}
      sensor: {heading_offset_deg: 45.0}
    - name: r3
      path: {kind: circle, center: [-6.0, 4.5], radius: 2.5, speed: 0.45, clockwise: true, phase: 1.5708}
      sensor: {heading_offset_deg: -45.0}
    - name: r4
      path: {kind: circle, center: [0.0, 4.5], radius: 2.5, speed: 0.35, clockwise: false, phase: 0.0}
      sensor: {heading_offset_deg: 45.0}
    - name: r5
      path: {kind: circle, center: [6.0, 4.5], radius: 2.5, speed: 0.4, clockwise: true, phase: 3.1416}
      sensor: {heading_offset_deg: -45.0}
parameters:
  pedestrians.count: {range: [16, 20], integer: true}
  cones.count: {range: [20, 28], integer: true}

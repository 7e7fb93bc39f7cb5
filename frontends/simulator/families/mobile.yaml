# The "mobile" preset (3 robots driving circles with drifting odometry, 4 pedestrians, 12 cones) with every
# tunable drawn per seed from a range around the preset's own value (the preset's value in the comment).
name: mobile
description: 3 robots on circles with drifting odometry, 3-6 people, 9-14 cones
base: mobile
parameters:
  sensor.person.sigma_radial: [0.035, 0.075]          # 0.05 m
  sensor.person.sigma_radial_per_m: [0.01, 0.03]      # 0.02 m per m
  sensor.person.sigma_bearing_deg: [0.6, 1.6]         # 1 deg
  sensor.person.fov_half_angle_deg: [55.0, 85.0]      # 75 deg
  sensor.person.max_range: [6.0, 9.0]                 # 8 m
  sensor.person.detection_probability: [0.82, 0.96]   # 0.9
  sensor.false_alarm_rate: [0.05, 0.2]                # 0.1 per robot per frame
  sensor.cone.sigma_radial: [0.02, 0.05]              # 0.03 m
  sensor.cone.sigma_bearing_deg: [0.6, 1.6]           # 1 deg
  sensor.cone.fov_half_angle_deg: [55.0, 85.0]        # 75 deg
  sensor.cone.max_range: [4.5, 7.0]                   # 6 m
  sensor.cone.detection_probability: [0.65, 0.9]      # 0.8
  pedestrians.count: {range: [3, 6], integer: true}   # 4
  pedestrians.speed_scale: [0.8, 1.25]                # 1: walking speeds as recorded
  cones.count: {range: [9, 14], integer: true}        # 12
  # One factor on the gyro bias sigma and on the standard deviations of the odometry random walk (so the
  # variances get its square): 1 = the preset's drift.
  drift:
    range: [0.75, 1.35]
    scales:
      odometry.gyro_bias_sigma: 1
      odometry.longitudinal_var_per_m: 2
      odometry.lateral_var_per_m: 2
      odometry.heading_var_per_rad: 2
      odometry.heading_var_per_m: 2
      odometry.translation_var_per_rad: 2

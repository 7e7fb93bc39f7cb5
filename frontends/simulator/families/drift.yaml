# mobile with 3-5 times the preset's odometry drift: the gyro bias sigma and the random walk's standard
# deviations times a factor of 3-5 (the variances times its square). Everything else as in mobile.
name: drift
description: mobile with 3-5 times the gyro bias and odometry random walk
extends: mobile
parameters:
  drift:
    range: [3.0, 5.0]
    scales:
      odometry.gyro_bias_sigma: 1
      odometry.longitudinal_var_per_m: 2
      odometry.lateral_var_per_m: 2
      odometry.heading_var_per_rad: 2
      odometry.heading_var_per_m: 2
      odometry.translation_var_per_rad: 2

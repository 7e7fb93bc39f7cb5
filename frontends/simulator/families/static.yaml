# The MOTLEE paper's first experiment: 4 stationary robots on the walls of the 10 x 10 m room facing inwards,
# 5 pedestrians, no landmarks at all, so that only the dynamic objects can correct the initial alignment. The
# variants are its initial-alignment error sigma_t (translation sigma [m]; heading sigma 8.12 deg per metre);
# for one seed they differ only in /scenario.initial_alignment. The preset's values are in the comments.
name: static
description: 4 robots on the walls, 5 people, no landmarks; initial alignment error sigma_t 0, 1, 2 m
base: static
scenario:
  cones: {count: 0}
parameters:
  sensor.person.sigma_radial: [0.035, 0.075]          # 0.05 m
  sensor.person.sigma_radial_per_m: [0.01, 0.03]      # 0.02 m per m
  sensor.person.sigma_bearing_deg: [0.6, 1.6]         # 1 deg
  sensor.person.fov_half_angle_deg: [55.0, 80.0]      # 70 deg
  sensor.person.max_range: [7.0, 9.5]                 # 8 m
  sensor.person.detection_probability: [0.82, 0.96]   # 0.9
  sensor.false_alarm_rate: [0.05, 0.2]                # 0.1 per robot per frame
  pedestrians.speed_scale: [0.8, 1.25]                # 1: walking speeds as recorded
variants:
  sigma_t=0: {initial_alignment.error_t: 0.0}
  sigma_t=1: {initial_alignment.error_t: 1.0}
  sigma_t=2: {initial_alignment.error_t: 2.0}

# Every setting with its default value (`motlee-graph replay --config FILE` takes any subset of it).
# Each key is documented where it is defined, in motlee_graph/config/sections.py; tests/test_config_files.py checks
# that this file equals the defaults.
tracker:
  acceleration_noise: 1.0
  process_noise_memory_frames: 300.0
  initial_speed_sigma: 1.0
  gate_probability: 0.999
  association_cost: likelihood
  track_gate_probability: 0.999
  id_convergence: tentative
  merge_distance: 0.3
  merge_gate_probability: 0.9
  merge_frames: 10
  confirm_hits: 3
  confirmation: hits
  score_false_confirm: 0.001
  score_true_drop: 0.01
  score_memory_frames: 300.0
  reidentify_by: likelihood_ratio
  lost_velocity_time: 3.0
  lost_speed_sigma: 0.75
  lost_existence_floor: 0.1
  reacquire_velocity: gap
  coast_frames: 10
  frame_counts: fixed
  lost_diffusion: 1.0
  kappa: 300
  tentative_kappa: 3
  consensus: true
  own_pose_uncertainty: recent
  pose_uncertainty_horizon: 2.0
  max_position_std: 3.0
  report_max_coast_std: 0.2
  alignment_error: auto
  coupling_sigma: 1.0
  coupling_release: 1.5
  correspondence_margin: 3.0
mapping:
  gate_probability: 0.99
  max_association_distance: 1.0
  confirm_hits: 3
  drift_rate: 0.0
  forget_after: 60.0
  share_period: 1.0
alignment:
  arun:
    source: auto
    tau_eta: 100
    dynamic_window: 100
    dynamic_max_age: 10.0
    min_landmark_pairs: 3
    icp_max_distance: 1.0
    reactive_gate: true
    gate_growth_rate: 2.5
    gate_unity_tolerance: 1.0
    degrees_per_metre: 8.1712
    covariance_scale_translation: 1.0
    covariance_scale_heading: 1.0
    covariance_floor_translation: 0.05
    covariance_floor_heading_deg: 0.5
    period: 1.0
  graph:
    smoother:
      period: 1.0
      lag: 30.0
      attach: observed
      robust_loss: cauchy
      robust_threshold: 2.0
      consistency_probability: 0.999
      random_walk_floor_translation: 0.002
      random_walk_floor_heading_deg: 0.02
      random_walk_scale: 1.0
      prior_sigma_translation: 0.3
      prior_sigma_heading_deg: 3.0
      unknown_prior_sigma_translation: 10.0
      unknown_prior_sigma_heading_deg: 90.0
    correspondences:
      use_static: true
      use_dynamic: true
      use_sightings: auto
      sighting_confidence: 0.99
      max_landmark_gap: 5.0
      icp_max_distance: 1.0
      icp_max_distance_limit: 1.0
      dynamic_decimation: 1
      landmark_covariance_floor: 0.0
    trust:
      relocalization: true
      relocalization_window: 8.0
      relocalization_threshold: 0.4
      relocalization_iterations: 200
      relocalization_check_periods: 1
      relocalization_search_periods: 1
      relocalization_startup_search: true
      relocalization_min_support: 15
      relocalization_ratio: 2.0
      relocalization_chance_test: true
      relocalization_min_simultaneous: 3
      relocalization_runner_up_simultaneous: 5
      relocalization_confirm_support: 5
      relocalization_established_ratio: 1.0
      relocalization_sigma_translation: 0.3
      relocalization_sigma_heading_deg: 3.0
      validation_min_support: 6
      validation_map_pairs: 3
      validation_map_distance: 0.3
      validation_sigma: 0.25
      validation_lapse_sigma: 0.5
      register_before_validation: true
      couple_before_validation: true
      provisional_before_check: true
    team:
      enabled: true
      consistency_probability: 0.999
      min_agreeing: 2
      max_age: 3.0
    feed_covariance: true
  output_period: 1.0
node:
  frame_deadline: 0.5
  stamp_window: 10.0
  bad_message_limit: 3
  isolation_period: 10.0

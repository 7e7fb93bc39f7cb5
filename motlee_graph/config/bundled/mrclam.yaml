# One config for every window of UTIAS MRCLAM dataset 6 (examples/mrclam_experiment.py).
# The tracked objects are the other robots: slow, smooth movers, reported by cameras in a fifth of the frames
# or fewer while in view. The importer's initial alignment comes from Vicon at the window start, so it is exact.
# Measured on the dataset's four 300 s windows (docs/benchmark.md, "Frame counts from the detector"): graph 0.264,
# against 0.158 with the initial-alignment prior alone; 0.253 since the Cauchy loss and the coupling hysteresis
# (docs/benchmark.md, "Wrong pairs inside the gate").
tracker:
  frame_counts: detector    # coast, tentative and report limits scaled to the cameras' estimated detection rate
  acceleration_noise: 0.3   # [m/s^2] the start of the process-noise estimate: iRobot Creates accelerate gently
  confirm_hits: 2           # tuned: a still unexplained gain (0.140 -> 0.159 alone on the second window)
  coupling_sigma: 0.5       # tuned: the alignment here is overconfident (NEES 30-75), so couple only where certain
alignment:
  graph:
    smoother:
      prior_sigma_translation: 0.05   # exact initial alignment (ground truth at the window start)
      prior_sigma_heading_deg: 1.0

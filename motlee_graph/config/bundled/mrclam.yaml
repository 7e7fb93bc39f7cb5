# One config for every window of UTIAS MRCLAM dataset 6 (examples/mrclam_experiment.py).
# The tracked objects are the other robots: slow, smooth movers seen a few times a second by cameras that
# report only about a third of what is in view, so tracks must coast longer and confirm sooner than for
# people. The importer's initial alignment comes from Vicon at the window start, so it is exact.
tracker:
  acceleration_noise: 0.3   # [m/s^2] iRobot Creates accelerate gently
  coast_frames: 30          # 3 s at 10 Hz: sightings are sparse
  confirm_hits: 2
  tentative_kappa: 8
  report_max_coast_std: null   # coasting between sparse sightings is the normal case, and stays right
  coupling_sigma: 0.5   # alignment errors here are large (wrong landmark pairs): couple only where certain
alignment:
  graph:
    smoother:
      prior_sigma_translation: 0.05   # exact initial alignment (ground truth at the window start)
      prior_sigma_heading_deg: 1.0
      consistency_probability: 0.95   # without barcodes some landmark and sighting pairs are wrong: gate them at 95 %

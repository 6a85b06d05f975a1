# Weak irregular targets (1e2-1e3 m^2) over sigma_0 = -15 dB clutter, base station off-centre at (15 km, -8 km):
# the quality report judges each target at its measured peak-to-background ratio and says why a check is not
# judged; the clutter-to-noise ratio measured outside/inside the 150 m clutter disc is compared with eq. (25)
# (tests/test_clutter_quality.py; a whole mission: scripts/mission.sh --params this file).
/**:
  ros__parameters:
    model:
      link:
        base_station_m: [15000.0, -8000.0, 0.0]
    scene:
      target_east_m: [-55.3, 12.9, 61.7, -20.4, 33.1, 80.0]
      target_north_m: [40.2, -63.8, 8.6, -11.7, 57.9, -70.0]
      target_rcs_m2: [1.0e+3, 5.0e+2, 3.0e+2, 1.0e+2, 2.0e+2, 1.0e+3]
      clutter_enabled: true
      clutter_seed: 7
      clutter_cell_m: 0.5
      clutter_diameter_m: 150.0

# Small mission for the fault-scenario tests (tests/test_faults_*.py): the default model with 80 s slots
# (N* = 38 instead of 152, so the planner searches 13 values of N), 20 s sim steps and the certified exact
# planner; echoes on the CSAR sweep only and no coverage tiles (as tests/data/no_tiles.yaml), imaged on a 256 px x 0.6 m
# grid, without the coherent full-circle image (no fault concerns it; tests/test_coherent.py and the reduced mission
# check it). About 10 s of wall time per run.
/**:
  ros__parameters:
    scene:
      tiles_enabled: false
    model:
      mission:
        slot_duration_s: 80.0
        start_time_s: 20.0
platform_sim:
  ros__parameters:
    platform_sim:
      step_s: 20.0
      telemetry_period_s: 20.0
      echo_sweeps: "1"
planner:
  ros__parameters:
    planner:
      method: exact
ground_station:
  ros__parameters:
    ground_station:
      image_size_px: 256
      pixel_spacing_m: 0.6
      coherent_image: false

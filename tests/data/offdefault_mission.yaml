# A scenario unlike the defaults, flown as separate processes in tests/test_multiprocess_mission.py (graph "c"):
# the reduced mission's time resolution (merged over it by the test), with the base station off-centre at
# (15 km, -8 km) (the link distance changes along every ring), a larger battery and stronger sun, and five
# irregularly placed targets of unequal RCS instead of the calibration lattice.
/**:
  ros__parameters:
    model:
      link:
        base_station_m: [15000.0, -8000.0, 0.0]
      energy:
        solar_efficiency_area_m2: 0.34
        battery_initial_wh: 2400.0
        battery_capacity_wh: 2400.0
    scene:
      target_east_m: [-55.3, 12.9, 61.7, -20.4, 33.1]
      target_north_m: [40.2, -63.8, 8.6, -11.7, 57.9]
      target_rcs_m2: [2.0e+4, 5.0e+3, 1.0e+4, 3.0e+3, 8.0e+3]
      # CTSSAR tiles unlike the defaults: larger, weaker, at other azimuths, controls farther out
      tile_diameter_m: 80.0
      tile_rcs_m2: 5.0e+3
      tile_azimuths_deg: [75.0, 195.0, 300.0]
      control_beyond_m: 500.0

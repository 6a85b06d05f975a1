# The base station moves to (20 km, 20 km, 0) at t = 7000 s, in sweep 3 (ring 3 is at z_max in both plans, so
# the re-plan's geometry there is the flown one). No echoes: only the link matters here.
mission:
  ros__parameters:
    faults:
      base_station_move:
        time_s: 7000.0
        position_m: [20000.0, 20000.0, 0.0]
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "none"

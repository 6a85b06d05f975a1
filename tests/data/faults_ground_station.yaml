# The ground station node is destroyed at t = 1000 s and a new one starts at t = 1600 s, both in the CSAR sweep.
mission:
  ros__parameters:
    faults:
      ground_station_restart:
        stop_time_s: 1000.0
        restart_time_s: 1600.0

# Two malformed and one oversized block (the limit is lowered to 1 MiB) published on /downlink/echo at t = 500 s.
mission:
  ros__parameters:
    faults:
      bad_echo:
        time_s: 500.0
        malformed: 2
        oversized: 1
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "none"
ground_station:
  ros__parameters:
    ground_station:
      max_echo_bytes: 1048576

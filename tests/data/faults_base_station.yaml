# The base station moves to (20 km, 20 km, 0) at t = 1500 s, in sweep 1: the planner re-plans the rest of the
# mission from the flown state (ring 1 committed; rings 2 and 3 give up a little coverage to pay the farther
# station's P_Com) and the simulator flies the re-plan whole from the next slot. Later, with ring 3 at its speed
# limit and the plan's energy binding, no re-plan could pay for it (docs/planner.md). No echoes: only the link
# matters here.
mission:
  ros__parameters:
    faults:
      base_station_move:
        time_s: 1500.0
        position_m: [20000.0, 20000.0, 0.0]
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "none"

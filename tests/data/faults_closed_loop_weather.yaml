# Closed loop, weather (issue 15): harvest at 70 % for one hour from 60 s into sweep 2 (the start-up plan's sweep 2
# starts at t = 3257.5 s), a cloud the plan does not know. Four sweeps and a 5200 Wh battery (energy binds at
# N* = 38), so rings 3 and 4 are free while the cloud is measured; the hour outlasts sweep 2 (3040 s) and the
# transfer, so the closed loop must infer the cloud (a harvest factor over planner.replan_trend_horizon_s) and book the part still to come
# before ring 3 is committed. Merged over faults_small.yaml (tests/test_closed_loop_mission.py).
/**:
  ros__parameters:
    model:
      mission:
        num_sweeps: 4
      energy:
        battery_initial_wh: 5200.0
        battery_capacity_wh: 5200.0
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "none"
      harvest_factor: 0.7
      harvest_factor_start_s: 3317.5
      harvest_factor_end_s: 6917.5

# Closed loop, efficiency (issue 15): propulsion power 3 % above the model from mid-sweep 2 (t = 4800 s) to the end
# (a headwind to hold the rings, a worn propeller), which the plan does not know. Four sweeps, 5200 Wh (energy binds
# at N* = 38), as faults_closed_loop_weather.yaml. Merged over faults_small.yaml (tests/test_closed_loop_mission.py).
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
      propulsion_factor: 1.03
      propulsion_factor_start_s: 4800.0

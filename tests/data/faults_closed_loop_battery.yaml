# Closed loop, battery below the plan (issue 15): the planner plans 3000 Wh (of 3100 Wh capacity), the simulator
# starts with 15 % less (2550 Wh). N is capped at 34 (planner.n_limit) and the base station is off-centre at
# (15 km, -8 km): at N = 34 the plan's energy binds (3000 Wh of the 3297 Wh the altitude limit would use) while
# the least energy of any altitudes is 2150 Wh, so a re-plan from the flown state (ring 1 flown as planned) can
# still complete; the start-up plan flown open loop browns out. Merged over faults_small.yaml
# (tests/test_closed_loop_mission.py).
/**:
  ros__parameters:
    model:
      link:
        base_station_m: [15000.0, -8000.0, 0.0]
      energy:
        battery_initial_wh: 3000.0
        battery_capacity_wh: 3100.0
planner:
  ros__parameters:
    planner:
      n_limit: 34
mission:
  ros__parameters:
    faults:
      sim_battery_wh: 2550.0
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "none"

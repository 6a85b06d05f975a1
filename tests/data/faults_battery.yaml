# The simulator's battery holds 1200 Wh (initial = capacity) while the planner plans with E_Ini = 1800 Wh.
mission:
  ros__parameters:
    faults:
      sim_battery_wh: 1200.0
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "none"

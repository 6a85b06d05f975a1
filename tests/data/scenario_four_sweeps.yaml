# Scenario suite: four sweeps (M = 4: CSAR ring 1, CTSSAR rings 2-4) with a larger battery to pay for them.
/**:
  ros__parameters:
    model:
      mission:
        num_sweeps: 4
      energy:
        battery_initial_wh: 6000.0
        battery_capacity_wh: 6000.0

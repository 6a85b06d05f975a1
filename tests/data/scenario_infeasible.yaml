# Scenario suite: a 100 Wh battery cannot fly even the cheapest plan (about 1.5 kWh): the planner must refuse
# with PlanInfeasibleError naming C14, and publish nothing.
/**:
  ros__parameters:
    model:
      energy:
        battery_initial_wh: 100.0
        battery_capacity_wh: 100.0

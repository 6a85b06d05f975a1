# Scenario suite: strong sun and a partly charged battery, so that some slots charge the battery (P_Har above
# the draw on the low ring): the charging regime of C9 (eta_b on charge, capacity clipping).
/**:
  ros__parameters:
    model:
      energy:
        solar_efficiency_area_m2: 0.40
        battery_initial_wh: 1500.0

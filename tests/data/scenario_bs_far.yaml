# Scenario suite: the base station far off-centre, 67 km from the scene centre at (60 km, -30 km), so the
# link distance changes along every ring and within every slot (C8 must hold at each slot's farthest point).
/**:
  ros__parameters:
    model:
      link:
        base_station_m: [60000.0, -30000.0, 0.0]

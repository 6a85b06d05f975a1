# Scenario suite: the base station off-centre at (15 km, -8 km), inside the rings' span (ring radii about
# 9-45 km): the distance to it swings most across each ring and within a slot.
/**:
  ros__parameters:
    model:
      link:
        base_station_m: [15000.0, -8000.0, 0.0]

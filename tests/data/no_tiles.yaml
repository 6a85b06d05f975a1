# Overlay for the graph tests that do not concern the CTSSAR products (two graphs on one host, start orders by
# hand, the off-default in-process flight, the fault scenarios): echoes on the CSAR sweep only and no coverage
# tiles, as before issue 12, so their wall time stays what it was. The CTSSAR products are checked on the
# reduced mission (tests/test_mission_integration.py) and on the off-default graph across processes
# (tests/test_multiprocess_mission.py, graph c).
/**:
  ros__parameters:
    scene:
      tiles_enabled: false
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "1"

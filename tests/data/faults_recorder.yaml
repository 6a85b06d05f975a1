# The recorder's writer is abandoned unclosed at t = 5000 s (sweep 2). Echoes on sweep 2 only: the gates of its
# coverage tiles (the CSAR scene at the centre is outside ring 2's swath), so that many 1 MiB chunks are complete
# before the kill without imaging the CSAR sweep.
/**:
  ros__parameters:
    scene:
      tiles_enabled: true
mission:
  ros__parameters:
    faults:
      recorder_kill_time_s: 5000.0
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "2"

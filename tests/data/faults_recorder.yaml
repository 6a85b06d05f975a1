# The recorder's writer is abandoned unclosed at t = 5000 s (sweep 2, whose echoes are synthesised but not
# imaged, so that many 1 MiB chunks are complete before the kill).
mission:
  ros__parameters:
    faults:
      recorder_kill_time_s: 5000.0
platform_sim:
  ros__parameters:
    platform_sim:
      echo_sweeps: "2"

# Downlink outage of 4 slots (320 s with faults_small.yaml's 80 s slots) in the CSAR sweep: the on-board
# buffer (8e9 bits, about 260 s of D_min) overflows, so the last blocks of the outage are dropped. Open loop
# (planner.closed_loop false): what the outage does when nothing re-plans; faults_closed_loop_outage.yaml flies
# the same outage closed loop (the backlog drained after it).
planner:
  ros__parameters:
    planner:
      closed_loop: false
mission:
  ros__parameters:
    faults:
      downlink_outage:
        start_slot: 5
        num_slots: 4

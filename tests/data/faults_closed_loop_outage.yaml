# Closed loop, link outage longer than the buffer can hold (issue 15 point 2): the outage of faults_outage.yaml
# (capacity 0 on slots 5-8 of the CSAR sweep, 320 s > the 259 s the 8e9-bit buffer holds at D_min) with the
# closed loop on (faults_outage.yaml flies it open loop). When the link is back the backlog (the full buffer) is
# above planner.replan_backlog_bits: the planner re-plans from the state with a drain of it over the rest of
# sweep 1. Merged over faults_small.yaml (tests/test_closed_loop_outage.py).
mission:
  ros__parameters:
    faults:
      downlink_outage:
        start_slot: 5
        num_slots: 4

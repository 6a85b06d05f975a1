# Reduced mission for the integration tests (tests/test_mission_integration.py, test_replay_mission.py,
# test_multiprocess_mission.py):  haps-mission --params tests/data/reduced_mission.yaml
# Merged over ros_ws/src/haps_model/config/haps_mission.yaml; every key not given here keeps its default.
# The model, the scene (9-target lattice, +-70.5 m) and the graph are unchanged: 3 sweeps (CSAR ring 1,
# CTSSAR rings 2-3), ring transitions, echoes of the CSAR sweep through the rate-limited downlink, C8
# monitor, 36 PFA sub-apertures of 10 deg and the combined image. Only resolution in time and image
# extent are coarser, where they buy wall time and change no physics.
/**:
  ros__parameters:
    model:
      mission:
        # Delta 20 -> 80 s. Resolution 3 fixes a revolution at N Delta, so the kinematic N range 100..152
        # becomes 25..38 with the same revolution times (ring-1 stall limit 3040 s = 38 x 80 s): the same
        # trajectory, a quarter of the N values to search (planning about 4x faster) and 114 slots instead of
        # 456. With the base station at the origin the link distance is constant on a ring, so the slot length
        # does not change P_Com or the C8 margin either.
        slot_duration_s: 80.0
        # lead-in 10 -> 40 s (not booked: E_Ini is the battery at the start of slot 1), so that every slot of
        # sweep 1 ends on the 20 s telemetry grid below
        start_time_s: 40.0
platform_sim:
  ros__parameters:
    platform_sim:
      # 1 -> 10 s: 962 steps instead of 9620. Slot length (80 s) and start time (10 s) are multiples, as the
      # simulator requires (a transition's last step is shorter). On a sweep the powers are constant within a
      # slot, so the flown energies are exact at any step; on a transition the midpoint rule runs at 10 s and
      # agrees with the planner's quadrature (haps_model.transitions) to O(step^2).
      step_s: 10.0
      # /odom, /battery, /downlink/state every 20 s (2 steps; 4 C8 samples per 80 s slot, one at each slot
      # end of sweep 1). Across processes this halves the telemetry rate the ground station must take while it forms
      # the final image (its keep_last 100 /downlink/state queue; haps_bringup/multiprocess.py)
      telemetry_period_s: 20.0
planner:
  ros__parameters:
    planner:
      # the certified exact search instead of the SCA: the same optimum to the solvers' tolerance
      # (docs/planner.md: SCA gap to exact 7.6e-6) in about half the time
      method: exact
ground_station:
  ros__parameters:
    ground_station:
      # 1024 x 0.25 m -> 448 x 0.5 m: 224 m square (+-112 m) holds the lattice (+-70.5 m) plus the quality
      # cuts (+-12 range cells of 3.36 m = 40 m); 0.5 m still samples the complex 10 deg sub-aperture image
      # at about twice its Nyquist rate (band 1/1.04 m^-1 cross-range, 1/3.55 m^-1 in range). The PFA
      # k-grid spacing is 2 pi / extent, so the k-space work and the pixels both shrink.
      image_size_px: 448
      pixel_spacing_m: 0.5

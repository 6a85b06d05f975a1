# HAPs-SAR mission: every parameter of the model, the scene, the nodes and the faults, in ROS 2 parameter-file form.
# Use it as `--ros-args --params-file haps_mission.yaml` for any node, or `--params` for the CLIs.
# A user file may give only the keys it changes; the rest come from this file. SI units throughout;
# angles in degrees where the key says _deg. Sources: [P] the paper (Table I/II, Sec. II),
# [N] a value the paper does not give (docs/model.md, "Default parameters and their sources"), [S] an imaging
# choice (docs/imaging.md), [USSA] US Standard Atmosphere 1976.
/**:
  ros__parameters:
    use_sim_time: true
    model:
      mission:
        num_sweeps: 3                   # M [P Table II]
        slot_duration_s: 20.0           # Delta, fixed slot length [docs/model.md deviation 3]
        altitude_min_m: 20000.0         # z_min, C15 [P Table I H1]
        altitude_max_m: 32000.0         # z_max, C15 [P Table I H2]
        start_time_s: 10.0              # sim time (s) at the start of slot 1; /clock starts at 0 (rclpy treats 0 as unset)
      platform:
        mass_kg: 75.0                   # Zephyr-class [N]
        wing_area_m2: 35.0              # S~ [N default set]
        aspect_ratio: 30.0              # R_w [N: 25-30]
        zero_lift_drag: 0.012           # C, C_D0 [N: 0.012-0.015]
        oswald_efficiency: 0.9          # e [N]
        propeller_efficiency: 0.8       # eta_p [N]
        motor_efficiency: 0.95          # eta_e [N]
        lift_coefficient_max: 1.3       # C_L^max, stall speed C16 [N: 1.2-1.5]
        speed_max_mps: 70.0             # V_max, C16 [N default set]
        bank_angle_max_deg: 15.0        # zeta_max, limits C6 [docs/model.md deviation 3]
        gravity_mps2: 9.80665           # g; the paper's Table I uses 9.8 [USSA g0]
      atmosphere:
        base_pressure_pa: 5474.889      # p_b1 at H1 [P Table I, USSA]
        base_temperature_k: 216.65      # T_b [P Table I, USSA]
        lapse_rate_k_per_m: 0.001       # L_b: USSA 20-32 km layer is +1.0 K/km; paper's 6.7 K/km is tropospheric [docs/model.md deviation 1]
        base_altitude_m: 20000.0        # H1 [P Table I]
        top_altitude_m: 32000.0         # H2 [P Table I]
        molar_mass_kg_per_mol: 0.0289644  # M-bar [P Table I]
        gas_constant_j_per_mol_k: 8.31432 # R [P Table I]
        specific_gas_constant_j_per_kg_k: 287.052  # R_s [P Table I]
        sea_level_pressure_pa: 101325.0 # p_0, for p_R in eq. (35) [P]
      radar:
        carrier_frequency_hz: 2.0e+9     # f [P Table II]
        tx_gain_db: 20.0                # G_t [P Table II]
        rx_gain_db: 20.0                # G_r [P Table II]
        pulse_duration_s: 1.0e-6        # T_p [P Table II]
        prf_hz: 1000.0                  # PRF [P Table II]
        pulse_bandwidth_hz: 1.0e+8       # B_w [P Table II]
        beamwidth_deg: 15.0             # alpha [P Table II]
        look_angle_deg: 25.0            # beta [P Table II]
        power_max_w: 39.81              # P_Rad^max = 46 dBm [P Table II]
        snr_min_db: -10.0               # SNR_min [P Table II]
        sigma0_db: -15.0                # sigma_0 [N]
        noise_figure_db: 5.0            # F_n [N: 5-6 dB]
        system_loss_db: 3.0             # L_s [assumed, typical]
        receiver_temperature_k: 290.0   # T, reference noise temperature [IEEE std]
        bits_per_complex_sample: 16.0   # 8-bit I + 8-bit Q; 1 reproduces eq. (17) literally [docs/model.md deviation 5]
      link:
        bandwidth_hz: 1.0e+8             # B_c [P Table II]
        power_max_w: 10.0               # P_Com^max = 40 dBm [P Table II]
        carrier_frequency_hz: 2.0e+9     # downlink carrier, for the free-space gain rho_0 [assumed: same band]
        tx_gain_db: 3.0                 # downlink antenna gains in rho_0 [assumed]
        rx_gain_db: 3.0
        noise_psd_dbm_per_hz: -174.0    # kT0 [N]
        noise_figure_db: 5.0            # BS receiver [N]
        base_station_m: [0.0, 0.0, 0.0] # (x_s, y_s, z_s) [P Table II]; Fig. 6 also uses (20 km, 20 km, 0)
        rate_margin: 1.0e-3             # C8 is strict (D_c > D_min): plans keep D_c >= (1 + margin) D_min
      energy:
        solar_constant_w_per_m2: 1367.0 # I_0 [P]
        extinction_coefficient: 0.32    # alpha_int [P]
        solar_efficiency_area_m2: 0.30  # eta_h A, effective, low sun [N default set 0.35, lowered so P_Mot > P_Har on every sweep: docs/planner.md]
        battery_initial_wh: 1800.0      # E_Ini, C13 [N default set 3000, lowered so the battery ends nearly empty at N*: docs/planner.md]
        battery_capacity_wh: 1800.0     # upper bound on E (battery starts full) [assumed]
        battery_reserve_wh: 0.0         # C14 lower bound on E; the paper uses 0
        charge_efficiency: 0.95         # eta_b [N]
        discharge_efficiency: 0.95      # eta_c [N]
      forecast:                         # the planner's knowledge of the weather and efficiency faults (docs/planner.md); 1 = no effect
        harvest_factor: 1.0             # P_Har (eq. 34) x this over [start, end) below
        harvest_factor_start_s: 0.0     # sim time (s) the forecast harvest factor starts
        harvest_factor_end_s: 0.0       # sim time (s) it ends; 0 = never
        propulsion_factor: 1.0          # P_Mot (eq. 29) x this from the start below on
        propulsion_factor_start_s: 0.0  # sim time (s) the forecast propulsion factor starts
    scene:
      # The 9-target lattice [S]: nominal spacing 70 m, i.e. >= 20 resolution cells in both axes of a 10 deg
      # sub-aperture at 20-24 km (range cell 3.35 m with the inscribed PFA rectangle, cross-range 0.92 m;
      # docs/imaging.md), each target offset by a distinct sub-cell amount (0.1-0.5 m) so that a mirrored or
      # shifted image fails the 0.1-cell position check. Ground plane, map frame (east, north), metres.
      target_east_m: [-70.13, 0.27, 70.41, -69.77, 0.13, 70.19, -70.31, 0.53, 69.87]
      target_north_m: [-70.29, -69.61, -70.07, 0.37, -0.09, -0.21, 70.11, 69.83, 70.47]
      # Calibration corner reflectors (a 2.5 m trihedral is about 1e4 m^2 at 2 GHz): with the planned P_Rad of
      # about 1.4 W at 20 km a 10 deg sub-aperture image then has about 42 dB peak SNR, enough to measure
      # sidelobes at the -13 dB level (10 m^2 would leave 12 dB).
      target_rcs_m2: [1.0e+4, 1.0e+4, 1.0e+4, 1.0e+4, 1.0e+4, 1.0e+4, 1.0e+4, 1.0e+4, 1.0e+4]
      # Imaged scene diameter D (m): sets the range gate and the presum (4 pi D sin(theta) / lambda pulses per
      # circle [S]); 220 m keeps the lattice corners (99.6 m from the centre) inside with a margin.
      scene_diameter_m: 220.0
      # Distributed clutter of sigma_0 = model.radar.sigma0_db (docs/imaging.md "Clutter"): one complex Gaussian
      # scatterer per cell of the square lattice inside the disc, far-field phase-history synthesis (one 2-D FFT
      # of the field, interpolated onto every pulse's k-space line). Off by default: the calibration lattice
      # needs no clutter; tests/data/weak_targets_clutter.yaml turns it on.
      clutter_enabled: false
      clutter_seed: 1                   # seed of the reflectivity field (the same field for every pulse)
      clutter_cell_m: 0.5               # lattice cell (m); below 1 m the mean power of every 10 deg sub-aperture image is uniform
      clutter_diameter_m: 180.0         # clutter disc (m) <= scene_diameter_m; the map grid outside it measures the noise
      # CTSSAR coverage tiles (haps_model.coverage, docs/imaging.md "CTSSAR rings"): small scenes of three point
      # targets plus sigma_0 clutter on every ring's swath (inner edge, middle, outer edge; three azimuths each),
      # placed from the plan's ring geometry, each with its own echo gate; control targets beyond the coverage
      # and on the ring boundaries. Explicit lists replace the default layout.
      tiles_enabled: true
      tile_diameter_m: 60.0             # tile (m): gate and presum; targets within 0.24 D of its centre
      tile_rcs_m2: 1.0e+4               # each tile target (a corner reflector, as the CSAR lattice)
      tile_clutter_enabled: true        # sigma_0 clutter over 0.8 of each tile (cell clutter_cell_m)
      # Not set here (an empty list has no type for rcl's YAML parser): tile_azimuths_deg (deg; unset: three 100 deg
      # apart, staggered by ring and position), tile_east_m / tile_north_m (explicit tile centres, map frame, m).
      tile_edge_margin_fraction: 0.08   # inner / outer tiles this fraction of the swath width inside its edges
      # control_east_m / control_north_m (not set: beyond the edge and on the ring boundaries) give explicit controls.
      control_beyond_m: 200.0           # the default beyond-coverage controls this far outside the outer edge
    # ---- platform_sim node (parameters prefixed 'platform_sim.', so a plain -p overrides them)
    platform_sim:
      step_s: 1.0                       # fixed sim step (s); slot length and start time must be whole multiples (a transfer's last step is shorter)
      real_time_factor: 0.0             # sim seconds per wall second; 0 = as fast as possible (still one step per executor turn)
      autostep: true                    # step on a steady-clock executor timer; false: the mission runner calls step()
      telemetry_period_s: 5.0           # period (sim s) of /odom, /battery, /downlink/state; a whole number of steps
      echo_sweeps: "all"                # sweeps with synthesised echoes: "all" (CSAR + coverage tiles), "1", "none" or a list "1,3"
      pulses_per_block: 64              # presummed pulses per /downlink/echo message
      buffer_capacity_bits: 8.0e+9      # on-board raw-data buffer (bits), 1 GB: about 200 s of D_min, 8 default blocks
      seed: 0                           # seed of the echo thermal noise
      transition_climb_power: false     # add W dz/dt / (eta_p eta_e) to eq. (29) during ring transitions (eq. 29 is level flight)
      harvest_factor: 1.0               # weather fault: P_Har x this over [start, end) below (cloud, low sun); 1 = the plan's model
      harvest_factor_start_s: 0.0       # sim time (s) the harvest factor starts
      harvest_factor_end_s: 0.0         # sim time (s) it ends; 0 = never
      propulsion_factor: 1.0            # efficiency fault: P_Mot x this from the start below on (headwind, worn propeller); 1 = the plan's model
      propulsion_factor_start_s: 0.0    # sim time (s) the propulsion factor starts
      battery_nominal_voltage_v: 0.0    # fixed pack voltage (V) for current and Ah in /battery; 0 = not modelled (NaN)
      max_echo_per_step: 1              # echo messages published per step at most; the rest wait (sim time holds) for later turns
      max_echo_rate_hz: 0.0             # echo messages per wall second at most (a bound for viewers); 0 = no bound
      flow_consumers: [ground_station, recorder, planner]  # node names the sim never outruns (flow/ack, docs/integration.md); [] = none
      flow_window_steps: 10             # steps the sim may run ahead of the slowest consumer's acknowledgement (<= 50)
      flow_settle_s: 1.0                # wall s with every consumer present before the first step (discovery settles)
    # ---- planner node (parameters prefixed 'planner.', so a plain -p overrides them)
    planner:
      method: algorithm1                # algorithm1: the paper's SCA (P5) over N; exact: the certified reference solver
      coverage_rtol: 1.0e-4             # N* = least N whose coverage is within this relative tolerance of the best
      n_max: 2000                       # cap on the N search when Proposition 1 gives no bound (P_Mot <= P_Har reachable)
      n_limit: 0                        # extra cap on the last N searched, for quick runs; 0 = none
      reserve_transitions: true         # book the ring transfers' energy (a function of the altitudes) in C14; the paper's plan omits them
      sca_max_iterations: 40            # iteration cap of one (P5) SCA run
      sca_rel_tol: 1.0e-6               # (P5) stops at relative coverage gain <= this (paper's delta_2; 1e-4 left per-N gaps up to 1e-3)
      sca_margin_rel: 1.0e-6            # relative safety margin on C6/C11/C14/C16 against solver round-off
      exact_tol_radius_rel: 2.0e-4      # exact solver stops at certified relative radius gap <= this (coverage gap <= 4e-4)
      setpoint_check_period_s: 1.0      # sim-time period (s) at which the node checks for a new slot to publish
      closed_loop: true                 # re-plan the rest of the mission from the flown state (docs/planner.md "Closed loop")
      replan_deviation_wh: 20.0         # re-plan when /battery is this far below the plan in force's prediction (Wh)
      replan_trend_window_s: 600.0      # sim s of /battery in the trend fit that predicts a brown-out before the end
      replan_min_interval_s: 300.0      # sim s after a re-plan before an automatic trigger (one cloud, one re-plan)
      replan_trend_shortfall_wh: 5.0    # re-plan when the battery trend takes the lowest level ahead this far below the reserve (Wh)
      replan_trend_horizon_s: 3600.0    # sim s a measured battery deficit trend is assumed to last (trend trigger, inferred cloud)
      replan_backlog_bits: 1.0e+9       # re-plan to drain the on-board backlog when /downlink/state reports more than this with the link up (bits)
    # ---- ground_station node (parameters prefixed 'ground_station.', so a plain -p overrides them)
    ground_station:
      subaperture_arc_deg: 10.0         # azimuth arc of one PFA sub-aperture (deg); 10 deg: 0.92 m cross-range [S]
      image_size_px: 1024               # map-grid image is image_size_px x image_size_px pixels
      pixel_spacing_m: 0.25             # map-grid pixel spacing (m); rows north to south, columns west to east
      window: rect                      # k-space window: rect, or taylor (nbar 4, -35 dB) [S]
      interpolation_taps: 8             # Kaiser-windowed sinc taps of each PFA interpolation stage (even, >= 8) [S]
      guard_pulses: 32                  # pulses kept beyond each end of a sub-aperture arc: >= half the decimating azimuth kernel (~25)
      min_coverage: 0.5                 # least fraction of a sub-aperture's pulses present to form it (gaps are zero-filled)
      coherent_image: true              # also form the coherent full-circle CSAR image (J0 PSF, 0.064 m; docs/imaging.md)
      warn_fraction: 5.0e-4             # C8 WARN when the margin (D_c - D_min) / D_min is below this (plans keep 1e-3: model.link.rate_margin)
      backlog_growth_slots: 3           # C8 WARN when the on-board backlog has grown over this many consecutive slots
      max_echo_bytes: 67108864          # an /downlink/echo message above this size (bytes) is rejected
      output_dir: ""                    # write final_image.png, subaperture.png, quality.json here ("" = do not write)
      csar_sweep: 1                     # sweep (1-based) imaged as the CSAR circle; its end triggers the final image
      diagnostics_period_s: 1.0         # sim-time period (s) of /diagnostics publication
      ring_band_fraction: 0.95          # CTSSAR tile arc: keeps >= this of the band (incidence varies along a pass)
      ring_max_arc_deg: 15.0            # CTSSAR tile arc: at most this bearing extent (0.6-0.7 m cross-range)
      ring_image_size_px: 384           # ring-tile image: 384 x 0.25 m = 96 m about the tile centre
      ring_pixel_spacing_m: 0.25
      ring_presum_steered: true         # the simulator steers a tile's presum to its centre's Doppler (haps_sim.echo)
      ring_pass_gap_s: 30.0             # a tile's pass is over once data 30 s later than its last pulse arrives
      coverage_pixel_m: 25.0            # flown-footprint raster cell (m): area error <= perimeter x cell (0.3 % by default)
      geotiff_crs: local                # coverage_map.tif: 'local' (map frame, origin = scene centre) or 'tmerc'
      geotiff_origin_lat_deg: 0.0       # geographic map origin for geotiff_crs tmerc (deg)
      geotiff_origin_lon_deg: 0.0
    # ---- mission node (parameters prefixed 'mission.', so a plain -p overrides them)
    # Fault scenarios of haps-mission (haps_bringup.faults, docs/faults.md); every default injects nothing.
    # Times are sim seconds; a fault acts at the first simulator step boundary at or after its time.
    faults:
      downlink_outage:
        start_slot: 0                   # first plan slot (1-based, over all sweeps) with link capacity 0
        num_slots: 0                    # slots without link (P_Com still drawn); 0 = no outage
      base_station_move:
        time_s: 0.0                     # sim time (s) the base station moves (planner re-plans); 0 = never
        position_m: [20000.0, 20000.0, 0.0]  # new (x_s, y_s, z_s) of the base station (m)
      sim_battery_wh: 0.0               # simulator battery (initial = capacity, Wh) unlike the planner's E_Ini; 0 = same
      ground_station_restart:
        stop_time_s: 0.0                # sim time (s) the ground station node is destroyed; 0 = never
        restart_time_s: 0.0             # sim time (s) a new ground station node starts (> stop_time_s)
      recorder_kill_time_s: 0.0         # sim time (s) the MCAP writer is abandoned unclosed (as SIGKILL); 0 = never
      bad_echo:
        time_s: 0.0                     # sim time (s) bad blocks are published on /downlink/echo; 0 = never
        malformed: 0                    # blocks with a wrong field layout
        oversized: 0                    # blocks one byte above ground_station.max_echo_bytes
# The recorder's parameters are not prefixed: its own section (a -p for them must name the node:
# -p recorder:discovery_period_s:=0.5; output_path is not set here, so -p output_path:=... works).
/**/recorder:
  ros__parameters:
    exclude_topics: [/rosout, /parameter_events]  # logs and parameter events are not mission data
    discovery_period_s: 0.2             # wall s between graph scans; well under platform_sim.flow_settle_s

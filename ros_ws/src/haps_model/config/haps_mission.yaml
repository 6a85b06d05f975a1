# HAPs-SAR mission: every tunable number of the project, in ROS 2 parameter-file form.
# Use it as `--ros-args --params-file haps_mission.yaml` for any node, or `--params` for the CLIs.
# A user file may give only the keys it changes; the rest come from this file. SI units throughout;
# angles in degrees where the key says _deg. Sources: [P] the paper (Table I/II, Sec. II),
# [N] shared/design/MODEL_NOTES.md, [S] shared/design/SAR_NOTES.md, [USSA] US Standard Atmosphere 1976.
/**:
  ros__parameters:
    use_sim_time: true
    model:
      mission:
        num_sweeps: 3                   # M [P Table II]
        slot_duration_s: 20.0           # Delta, fixed slot length [N res. 3]
        altitude_min_m: 20000.0         # z_min, C15 [P Table I H1]
        altitude_max_m: 32000.0         # z_max, C15 [P Table I H2]
        start_time_s: 10.0              # sim time (s) at the start of slot 1; /clock starts at 0 (rclpy treats 0 as unset)
        coverage_form: exact            # exact: pi (x_M - z_M tan a2)^2 [N res. 4]; paper: eq. (13)-(16) sum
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
        bank_angle_max_deg: 15.0        # zeta_max, limits C6 [N res. 3]
        gravity_mps2: 9.80665           # g; the paper's Table I uses 9.8 [USSA g0]
      atmosphere:
        base_pressure_pa: 5474.889      # p_b1 at H1 [P Table I, USSA]
        base_temperature_k: 216.65      # T_b [P Table I, USSA]
        lapse_rate_k_per_m: 0.001       # L_b: USSA 20-32 km layer is +1.0 K/km; paper's 6.7 K/km is tropospheric [N res. 1]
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
        bits_per_complex_sample: 16.0   # 8-bit I + 8-bit Q; 1 reproduces eq. (17) literally [N res. 5]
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
        solar_efficiency_area_m2: 0.35  # eta_h A, effective, low sun [N default set]
        battery_initial_wh: 3000.0      # E_Ini, C13 [N default set]
        battery_capacity_wh: 3000.0     # upper bound on E (battery starts full) [assumed]
        battery_reserve_wh: 0.0         # C14 lower bound on E; the paper uses 0
        charge_efficiency: 0.95         # eta_b [N]
        discharge_efficiency: 0.95      # eta_c [N]
        transition_duration_s: 120.0    # ring-to-ring transfer flown by the simulator [N res. 11]
    scene:
      # The 9-target lattice [S]: spacing >= 20 resolution cells, each target offset by a distinct
      # sub-pixel amount so that a mirrored or shifted image cannot pass. Ground plane, map frame (m).
      target_east_m: [-70.13, 0.27, 70.41, -69.77, 0.13, 70.19, -70.31, 0.53, 69.87]
      target_north_m: [-70.29, -69.61, -70.07, 0.37, -0.09, -0.21, 70.11, 69.83, 70.47]
      target_rcs_m2: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
      scene_diameter_m: 200.0

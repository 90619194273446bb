# Table 1 of Xi, Wan, Qin, "Pre-compensation of Friction for CNC Machine Tools through
# Constructing a Nonlinear Model Predictive Scheme" (NMPFP): the authors' 3-axis
# open-architecture mill. Every key carries its unit; the comment repeats it in the paper's form.
name: mill
sample_period_s: 0.001          # s, T_s (1 kHz control board)

motion:                         # path limits the paper plans with (S-shaped feedrate, its Ref. 45)
  feed_max_mm_s: 20.0           # mm/s
  acceleration_max_mm_s2: 200.0 # mm/s^2
  jerk_max_mm_s3: 2000.0        # mm/s^3
  rapid_mm_s: 50.0              # mm/s, G0 path speed
  blend_tolerance_mm: 0.01      # mm, corner tolerance under G64 without P
  settle_s: 0.5                 # s, end point held after the last move (drives settle, u_c ramps out)

axes:
  X:
    servo:
      Ka_A_per_V: 3.1201        # A/V
      Kt_Nm_per_A: 0.8910       # N·m/A
      rg_mm_per_rad: 1.5915     # mm/rad (10 mm pitch)
      J_kg_m2: 3.3177e-3        # kg·m²
      B_kg_m2_per_s: 0.0192     # kg·m²/s
    controller:
      Kf: 1.0                   # velocity feedforward, 1
      Kp_rad_per_mm_s: 102.2    # rad/(mm·s)
      Kv_V_s_per_rad: 0.1846    # V·s/rad
      Tv_s: 0.12                # s
    friction:                   # eq. (7), in V
      ds_pos_V: 0.6481
      ds_neg_V: -0.8235
      dc_pos_V: 0.5326
      dc_neg_V: -0.6459
      omega_zero_rad_s: 0.2     # rad/s, Ω_ω
      omega1_pos_rad_s: 0.8227  # rad/s
      omega1_neg_rad_s: -0.6357 # rad/s
      omega2_pos_rad_s: 0.8227  # rad/s
      omega2_neg_rad_s: -0.6357 # rad/s
    limits:
      velocity_mm_s: 50.0       # mm/s
      acceleration_mm_s2: 200.0 # mm/s^2
      jerk_mm_s3: 2000.0        # mm/s^3
      travel_mm: [-150.0, 150.0]
  Y:
    servo:
      Ka_A_per_V: 3.1201        # A/V
      Kt_Nm_per_A: 0.8910       # N·m/A
      rg_mm_per_rad: 1.5915     # mm/rad
      J_kg_m2: 3.8650e-3        # kg·m²
      B_kg_m2_per_s: 0.0219     # kg·m²/s
    controller:
      Kf: 1.0
      Kp_rad_per_mm_s: 102.2    # rad/(mm·s)
      Kv_V_s_per_rad: 0.2151    # V·s/rad
      Tv_s: 0.12                # s
    friction:
      ds_pos_V: 0.8187
      ds_neg_V: -0.9065
      dc_pos_V: 0.6949
      dc_neg_V: -0.8740
      omega_zero_rad_s: 0.2
      omega1_pos_rad_s: 0.5890
      omega1_neg_rad_s: -1.2170
      omega2_pos_rad_s: 0.5890
      omega2_neg_rad_s: -2.2011
    limits:
      velocity_mm_s: 50.0
      acceleration_mm_s2: 200.0
      jerk_mm_s3: 2000.0
      travel_mm: [-100.0, 100.0]
  Z:
    servo:
      Ka_A_per_V: 3.1201        # A/V
      Kt_Nm_per_A: 0.8910       # N·m/A
      rg_mm_per_rad: 6.3662     # mm/rad (40 mm lead)
      J_kg_m2: 15.974e-3        # kg·m²
      B_kg_m2_per_s: 0.0041     # kg·m²/s
    controller:
      Kf: 1.0
      Kp_rad_per_mm_s: 50.00    # rad/(mm·s)
      Kv_V_s_per_rad: 0.3500    # V·s/rad
      Tv_s: 0.12                # s
    friction:
      ds_pos_V: 1.0412
      ds_neg_V: -0.2210
      dc_pos_V: 0.9599
      dc_neg_V: -0.1606
      omega_zero_rad_s: 0.2
      omega1_pos_rad_s: 0.6615
      omega1_neg_rad_s: -2.1453
      omega2_pos_rad_s: 0.6907
      omega2_neg_rad_s: -2.8072
    limits:
      velocity_mm_s: 50.0
      acceleration_mm_s2: 200.0
      jerk_mm_s3: 2000.0
      travel_mm: [-100.0, 50.0]

nmpfp:                          # Section 3 and 4.1 of the paper
  n_p: 100                      # samples, prediction horizon
  n_c: 100                      # samples, control horizon
  n_apply: 10                   # samples applied per window
  du_max_V: 0.03                # V per sample, Δū of eq. (17)
  max_iterations: 4             # SCP subproblems per window (sets the p99 latency)
  tolerance_um2: 0.01           # µm², stop when the predicted decrease of J is below this
  tolerance_rel: 0.0            # or stop when the predicted decrease is below this share of J
  trust_radius: 1.0             # initial trust region on Δu_c/Δū (the box is [-1, 1])
  polish_iterations: 0          # L-BFGS-B iterations on the true cost after the SCP (0: off)
  prox_weight: 1.0e-4           # µm² per (Δu_c/Δū)², keeps steps unique where the drive sticks
  rest_samples: 300             # samples, a still reference this long splits into chunks
  # Robust variants (postproc/nmpfp/predict.py), off here: [1.0] and 0 are eq. (14) exactly.
  friction_scales: [1.0]        # the cost averages ||E||² over friction models × these
  friction_scales_levels: all   # all: d_s± and d_c± scaled; static: d_s± only (break-away margin)
  input_weight: 0.0             # µm² per V², weight of ||U||² (an MPC input weight)
  # Where the axis' reference stands still, eq. (7) sticks and the cost cannot tell a held u_c
  # from none; a real drive creeps under it (pre-sliding) and its integrator winds against it.
  rest_weight: 1.0              # µm² per V², weight of u_c² on a still reference (0: eq. 14)
  # Where an axis starts after a long rest, its start is planned from these drive states
  # (postproc/nmpfp/compensate.py): h, settled on R with the integrator holding h × the
  # friction held at the stop (start_held: stop) or the last Coulomb level (coulomb), or
  # "model", eq. (7)'s rigid-stick rest state, whose integrator winds up over the rest.
  # [0.0], a creeping drive's settled rest, is what the creeping plants reward (README); it is
  # off because a rigid drive (with or without backlash) does wind up its integrator there
  start_scenarios: [model]
  start_held: coulomb           # what h multiplies: coulomb | stop

setup:                          # for the G-code interpreter
  g28_mm: [0.0, 0.0, 0.0]       # mm, machine coordinates of G28
  g30_mm: [0.0, 0.0, 0.0]       # mm, machine coordinates of G30
  work_offsets_mm:              # mm, machine coordinates of each work zero
    G54: [0.0, 0.0, 0.0]
  tool_lengths_mm:              # mm, G43 H<n> length offsets
    1: 0.0

# gcode:                        # how the front end reads this machine's programs
#   dialect: linuxcnc           # linuxcnc (default) | fanuc | grbl: whose G-code the CAM post writes

controller:
  writers: [csv, npz]

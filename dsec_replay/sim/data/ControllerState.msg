# dsec_replay_msgs/ControllerState: the safety controller's state at one control instant.
# One entry per monitored (robot primitive, human body part) pair in every float64[] array,
# in the order of `pairs` (pair name: "<primitive>~<body part>").
# The last four arrays (power balance and binding flag) were appended after dsec-replay 0.1.0's
# first recordings; a recorder without those simulator columns writes zeros and lists the fields
# in the run info's recorder.zero_filled (see docs/recorder.md).
std_msgs/Header header
string controller          # fi | bec | dsec (fixed impedance, BEC, DSEC-Aware)
string[] pairs             # monitored pair names
float64[] energy_j         # E_j: kinetic energy of the pair's critical point along the approach direction (J)
float64[] energy_bound_j   # Ebar_j: the pair's energy bound (J)
float64[] damping_nspm     # d_j: added directional damping of the pair (N s/m)
float64[] distance_m       # distance between the primitive and the body part (m)
float64[] v_proj_mps       # approach speed projected on the separation direction (m/s)
float64[] f_imp_n          # predicted impact force of the pair (N)
float64[] danger_index     # Danger Index of the pair (dimensionless)
float64 kinetic_energy_j   # robot kinetic energy (J)
float64 bec_damping        # BEC global damping gain (1/s)
float64 bec_bound_j        # BEC global energy bound (J)
float64[] p_ext_w                # P_ext,j: external power on the pair's approach energy the law used (W)
float64[] p_damp_w               # P_damp,j = d_j v_proj,j^2: power dissipated by the pair's applied damping (W)
float64[] binding                # 1.0 where the law applied damping to the pair at this step, else 0.0 (1)
float64[] energy_bound_rate_jps  # dEbar_j/dt: rate of the pair's energy bound the law used (J/s)

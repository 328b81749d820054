# The gains in force in the controller, published on every change.
std_msgs/Header header
# pd, travel_rate, lqr, lqr_integral, manual
string mode
# Where the controller takes its state from: measurement or estimate.
string state_source
# u = P r - K x in the LQR modes (u = [V_s~, V_d~]); empty in the monovariable modes.
Matrix k
Matrix p
Matrix q
Matrix r
# Closed-loop poles of the linear design.
float64[] poles_real
float64[] poles_imag
int32 controllability_rank
# Scalar gains of the monovariable modes (NaN where they do not apply).
float64 k_pp
float64 k_pd
float64 k_rp
float64 rho
float64 k_ep
float64 k_ei
float64 k_ed
# Equilibrium voltage sum the controller feeds forward.
float64 v_s_star
# Anti-windup scheme for the integral states.
string anti_windup
# The run this controller answers (0: none yet), its node's fully qualified name, and
# when it began to answer that run (its clock): of two controllers of one run, the one
# that began later refuses to go on, naming the other.
uint32 run_id
string node
builtin_interfaces/Time run_since

# Motor command: total voltages, equilibrium feed-forward included.
# V_f = (v_s + v_d) / 2, V_b = (v_s - v_d) / 2; the plant saturates each at its limit.
std_msgs/Header header
# seq of the Measurement this command answers.
uint64 seq
float64 v_s
float64 v_d
# run_id of the Measurement this command answers: a plant drops a command of another run.
uint32 run_id
# Who sent it: the publishing node's fully qualified name (/controller). A plant answers
# the first controller of its run only and drops the commands of any other (one
# controller per run, docs/safety.md).
string controller

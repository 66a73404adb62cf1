# State of the well controller of one T-Platform (tplat_sensing.control.WellController),
# published with every voltage command it sends.

std_msgs/Header header             # stamp: that of the pose the command answers
string mode                        # waiting | regulate | switch | capture | pause | stopped | aborted
int32 well                         # the estimate's well: +1 (alpha > 0) or -1 (alpha < 0); 0 before the first pose
int32 target_well                  # the reference's well
float64 alpha_reference            # [rad] the reference as regulated (clipped to the well's reachable range)
float64 alpha_error                # [rad] alpha_reference - estimated alpha
float64 delta_v                    # [V] Delta v (4.29) applied: v_DE1 - v_DE2
bool saturated                     # the command is at its well's usable Delta v limit (integrator frozen)
bool switch_impossible             # one 0-V well only (monostable): switching is not attempted
uint32 attempts                    # switch attempts for the present target well
string stop_reason                 # why the last safe stop happened ('' if none)

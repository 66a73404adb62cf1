# True state of the simulated plant, published by the simulator only.
#
# For evaluation tools; estimators never read it.

std_msgs/Header header             # stamp: simulated sample time
float64[3] q                       # [m, m, rad] q_x, q_y, alpha of the top plate, eq. (4.3)
float64[3] q_dot                   # [m/s, m/s, rad/s]
float64[2] dea_length              # [m] effective DEA lengths l_DE, eq. (4.7)
float64[2] capacitance             # [F] true DEA capacitances C(l, v)
float64[2] actuation_voltage       # [V] amplifier actuation voltage, injection excluded
float64[3] external_force          # [N, N, N m] external push on the top plate (F_x, F_y, M_z)

# Camera-tracked distance between the two attachment points of each DEA.
#
# Ground truth from the optical tracking stub, for evaluation and calibration
# only: no estimator may subscribe to it. This is ||p_j - d_j|| of eq. (4.7),
# i.e. before the passive clamp lengths 2 l_crj are subtracted (the camera
# cannot see them, thesis sec. 4.3.3).

std_msgs/Header header             # stamp: capture time of the camera frame
float64[2] pivot_distance          # [m] DEA 1 (left), DEA 2 (right)
float64 stddev                     # [m] standard deviation of each distance

# Health of one pose-estimator update, for controllers: published right after each
# pose/odometry message when the sensing node's publish_health parameter is on.

std_msgs/Header header             # stamp: that of the pose/odometry message it describes
float64 nis                        # normalised innovation squared of this update (NaN: no measurement update)
uint32 resets                      # filter restarts since start; a rise means the pose restarted from the model
uint32 updates                     # pose updates published since start

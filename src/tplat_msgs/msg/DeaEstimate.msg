# Actuator-level self-sensing of one T-Platform (thesis sec. 5.1.1): per DEA, one value
# per injection period (1 kHz by default), from the amplifier's voltage and current.

# Health bits, one bit field per DEA (see `health`).
uint32 HEALTH_OK = 0
uint32 HEALTH_LOW_EXCITATION = 1   # the injection is missing or too weak: estimates are held, not updated
uint32 HEALTH_INVALID_SAMPLES = 2  # NaN/Inf samples were skipped in this period
uint32 HEALTH_GAP = 4              # a lost amplifier block (sequence gap) lies in or before this period
uint32 HEALTH_CONVERGING = 8       # the estimator (re)started recently and has not settled yet
uint32 HEALTH_SATURATED = 16       # the amplifier reported saturation in this period

std_msgs/Header header             # stamp: time of the last sample of the injection period described
float64[2] length                  # [m] estimated effective DEA lengths l_DE (length map, eq. (5.10) or (3.57))
float64[2] capacitance             # [F] RLS estimate, eq. (5.3)-(5.4)
float64[2] resistance              # [Ohm] RLS estimate of the series resistance R_s
float64[2] actuation_voltage       # [V] mean amplifier voltage over the period (the injection averages out)
float64[2] excitation              # [A] RMS of the current-difference regressor over the period
float64[2] covariance_trace        # [Ohm^2/A^2] trace of the RLS covariance P
uint32[2] health                   # bitwise OR of the HEALTH_* flags
uint32 skipped_samples             # NaN/Inf samples skipped in this period (both DEAs)
uint64 lost_blocks                 # amplifier blocks lost so far (sequence gaps), cumulative

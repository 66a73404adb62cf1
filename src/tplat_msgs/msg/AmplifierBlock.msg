# A block of consecutive samples from the HV amplifiers of one T-Platform.
#
# All channels are sampled synchronously. Sample k of channel c was taken at
#   header.stamp + k / sample_rate
# and is stored at index c * samples_per_channel + k (channel-major).
# Voltages and currents are float32: they come from a 16-bit ADC, whose codes
# float32 represents to better than 1e-3 of one quantization step.

# Status flags, one bit field per channel (see `status`).
uint32 STATUS_OK = 0
uint32 STATUS_CLAMPED = 1          # the actuation command was outside 0..3 kV and was clamped
uint32 STATUS_REJECTED = 2         # a NaN/Inf command was rejected; the last valid one is held
uint32 STATUS_STALE_COMMAND = 4    # no fresh command within the timeout; output ramped to the safe value
uint32 STATUS_INJECTION_OFF = 8    # the 1 kHz sensing injection is switched off
uint32 STATUS_SATURATED = 16       # the amplifier output or an ADC channel is at its limit
uint32 STATUS_DISCONNECTED = 32    # no DEA load detected on the channel

std_msgs/Header header             # stamp: sample time of the first sample of the block
uint64 sequence                    # block counter, +1 per block; a gap means lost blocks
float64 sample_rate                # [Hz] sampling rate of all channels (nominally 10000)
uint32 num_channels                # number of DEA channels (2 for the T-Platform)
uint32 samples_per_channel         # samples per channel in this block
float32[] voltage                  # [V] measured DEA voltage, actuation + injection, channel-major
float32[] current                  # [A] measured DEA current, channel-major
uint32[] status                    # per channel: bitwise OR of the STATUS_* flags over the block

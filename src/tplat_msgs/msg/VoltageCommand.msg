# Actuation voltage command for the two DEAs of one T-Platform.
#
# The amplifier accepts 0..3000 V per channel; values outside are clamped and
# NaN/Inf values are rejected (reported in AmplifierBlock.status). The 1 kHz
# sensing injection is added by the amplifier and is not part of the command.

std_msgs/Header header             # stamp: time the command was issued (the controller node: the stamp of the
                                   # pose it answers, so that now - stamp is the sample-to-command latency)
float64[2] voltage                 # [V] commanded actuation voltage: [DEA 1 (left), DEA 2 (right)]

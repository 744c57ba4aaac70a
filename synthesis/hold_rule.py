"""The hold rule's figures, without the arrays that apply them (`synthesis.hold`): imported by
the servo's ratings (`sim.servo`) and the print's model, which ``--help`` reads, so nothing
heavy is imported here.
"""

from __future__ import annotations

# A held pose stands short of its goal by at most this fraction of the crank's turn to the
# nearest other pose, so that the bodies stand near their key poses, not part of the way
# back to the last one.
HOLD_TOL = 0.1
# The proportional gain of a Dynamixel X-series position loop [N m/rad] at its shipped
# Position P Gain (800): MuJoCo Menagerie's ROBOTIS OP3 (robotis_op3/op3.xml, 20 x
# XM430-W350) identifies kp 21.1 N m/rad by system identification. Every servo that
# `sim.servo` rates has this gain, so the search needs no servo's name to use it.
POSITION_GAIN_NM_PER_RAD = 21.1
# PLA as printed: 1.24 g/cm^3 (the filament makers' figure) = 1240 kg/m^3.
PLA_DENSITY_KG_M3 = 1240.0
# The plane's gravity [m/s^2], along -y: the linkage stands upright, as verify's default.
GRAVITY_M_S2 = 9.81

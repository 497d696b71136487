# "orca": the 1:43 Kyosho dnano car of the ORCA platform. Source: A. Liniger, A. Domahidi,
# M. Morari, "Optimization-based autonomous racing of 1:43 scale RC cars", Optimal Control
# Applications and Methods 36(5), 2015 (identified model, Table 1), values as in DESIGN.md and in
# the public MPCC code (alexliniger/MPCC, Params/model.json).
# Chosen here: v_kin / v_kin_min (blend speeds), body dimensions (a 1:43 car is ~0.1 m long),
# delta_max (the MPCC bound 0.35 rad), v_max (~3.5 m/s in the MPCC bounds), physics_dt.
name: orca
description: Liniger's 1:43 ORCA racing car (MPCC, 2015).
source: "Liniger, Domahidi, Morari, Optim. Control Appl. Methods 36(5), 2015"
m: 0.041
I_z: 27.8e-6
l_f: 0.029
l_r: 0.033
B_f: 2.579
C_f: 1.2
D_f: 0.192
B_r: 3.3852
C_r: 1.2691
D_r: 0.1737
C_m1: 0.287
C_m2: 0.0545
C_roll: 0.0518
C_d: 0.00035
delta_max: 0.35
v_max: 3.5
v_kin: 0.3
v_kin_min: 0.15
tau_kin: 0.02
length: 0.1
width: 0.05
height: 0.03
wheel_radius: 0.0125
wheel_width: 0.008
track_width: 0.043
cg_height: 0.012
physics_dt: 0.0025

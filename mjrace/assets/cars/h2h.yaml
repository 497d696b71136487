# "h2h": the car of the paper's Unity simulator (Towards Optimal Head-to-head Autonomous Racing
# with Curriculum RL; same car as Thakkar et al. 2022, "Hierarchical control for head-to-head
# autonomous racing"). Source: the authors' Unity code, as recorded in /work/shared/DESIGN.md
# ("Reference numbers"): m = 1, I_z = 0.0488, l_f = l_r = 0.3125, B = 4, C = 1.5, D = 10 front
# and rear, C_m1 = 15, C_m2 = 0.25, C_d = 0, kinematic model below 3 m/s, top speed ~20 m/s.
# Top speed: eq. 2 with C_d = 0 has none below 60 m/s, so the source's ~20 m/s is enforced by the
# drivetrain's speed limiter (v_limit: full drive up to v_max = 20, none at 21 m/s).
# Not published there (chosen here, documented in docs/vehicle.md): C_roll = 0 (none in their
# model), delta_max, body dimensions, centre-of-mass height, physics_dt (step study).
name: h2h
description: The authors' Unity kart (paper and Thakkar et al. 2022), SI units scaled to 1 kg.
source: "Authors' Unity car via DESIGN.md; dimensions and delta_max chosen for mjrace"
m: 1.0
I_z: 0.0488
l_f: 0.3125
l_r: 0.3125
B_f: 4.0
C_f: 1.5
D_f: 10.0
B_r: 4.0
C_r: 1.5
D_r: 10.0
C_m1: 15.0
C_m2: 0.25
C_roll: 0.0
C_d: 0.0
delta_max: 0.4
v_max: 20.0
v_limit: 21.0
v_limit_band: 1.0
v_kin: 3.0
v_kin_min: 1.5
tau_kin: 0.05
length: 0.9
width: 0.45
height: 0.25
wheel_radius: 0.08
wheel_width: 0.06
track_width: 0.38
cg_height: 0.1
physics_dt: 0.005

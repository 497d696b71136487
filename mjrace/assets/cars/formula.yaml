# "formula": a full-size race car for real circuits. Source: the vehicle parameters of TUM's
# global race-trajectory optimisation (TUMFTM/global_racetrajectory_optimization,
# params/racecar.ini, a Roborace-type car; Heilmeier et al., "Minimum curvature trajectory
# planning and control for an autonomous race car", Vehicle System Dynamics 58(10), 2020):
#   mass 1200 kg, I_z 1200 kg m^2, wheelbase front/rear 1.6/1.4 m, length 4.7 m, width 2.0 m,
#   v_max 70 m/s, dragcoeff 0.75 kg/m (= C_d), c_roll 0.013, f_drive_max 7000 N, delta_max 0.35.
# Derived here (see docs/vehicle.md):
#   C_roll = c_roll * m * g = 0.013 * 1200 * 9.81 = 153 N;  C_m1 = f_drive_max = 7000 N;
#   C_m2 = 45 N s/m so that the top speed of F_rx = 0 is 70 m/s;
#   D = mu * static axle load with mu = 1.2 (DESIGN.md: friction near 1.2 g):
#     D_f = 1.2 * 1200 * 9.81 * 1.4 / 3.0 = 6592 N, D_r = 1.2 * 1200 * 9.81 * 1.6 / 3.0 = 7534 N;
#   B, C: TUM's magic formula has E = 1, C = 2.5, B = 10 (D sin(C atan(atan(B a)))); eq. 2 has no
#     E, so C = 1.7, B = 14.7 keep its cornering stiffness (B C = 25) and peak slip (0.09 rad).
#   v_kin = 10 m/s, v_kin_min = 5 m/s: below ~10 m/s the lateral/yaw modes of this stiff tire
#     (~100 1/s) are too fast for a 5 ms explicit step; the kinematic blend covers them
#     (validation: yaw-rate error 7 % at v_kin = 5, 3.7 % at v_kin = 10; docs/vehicle.md).
#   physics_dt = 5 ms: the tire dynamics alone allow 10 ms, but wall contacts penetrate 9 cm
#     at 10 ms against 1.3 cm at 5 ms (docs/vehicle.md).
name: formula
description: Full-size race car (TUM / Roborace-type parameters), 1200 kg, up to 70 m/s.
source: "TUMFTM/global_racetrajectory_optimization params/racecar.ini; Heilmeier et al. 2020"
m: 1200.0
I_z: 1200.0
l_f: 1.6
l_r: 1.4
B_f: 14.7
C_f: 1.7
D_f: 6592.0
B_r: 14.7
C_r: 1.7
D_r: 7534.0
C_m1: 7000.0
C_m2: 45.0
C_roll: 153.0
C_d: 0.75
delta_max: 0.35
v_max: 70.0
v_kin: 10.0
v_kin_min: 5.0
tau_kin: 0.1
length: 4.7
width: 2.0
height: 1.0
wheel_radius: 0.33
wheel_width: 0.3
track_width: 1.6
cg_height: 0.38
physics_dt: 0.005

"""Index layout of the plant's continuous state, its discrete state, inputs and measurements.

Kept in one place so the plant, the sensor model, the controllers and the simulated rig node
agree; numba treats these module-level integers as compile-time constants.
"""

# continuous plant state x (sec. 8.1)
X_ALPHA, X_WR, X_TH, X_WP, X_XP, X_VP = 0, 1, 2, 3, 4, 5
X_PCAP, X_PANN, X_PS, X_PN, X_Z, X_ZD, X_Y, X_YD, X_PPN, X_UV = 6, 7, 8, 9, 10, 11, 12, 13, 14, 15
NX = 16

# discrete plant state d: stick flags, distributor, positioner PI, last evaluated loads
D_STUCK_R, D_STUCK_P, D_DIST, D_DIST_TGT, D_DIST_T, D_SAFE = 0, 1, 2, 3, 4, 5
D_POS_I, D_POS_U, D_POS_CNT, D_PREVW_R, D_PREVW_P = 6, 7, 8, 9, 10
D_TA_R, D_TS_R, D_TA_P, D_TS_P, D_MC = 11, 12, 13, 14, 15
D_PCAP, D_PANN, D_FHYD, D_QD = 16, 17, 18, 19
D_ONSTOP = 20
D_POS_REF, D_POS_REFINIT = 21, 22  # the positioner's filtered setpoint and its "started" flag
D_RK_STEPS = 23  # RK4 steps taken, fine steps included (a diagnostic of the integrator's work)
ND = 24

# inputs held over a control period: valve command (A), Pref (B), distributor command (B:
# +1 annulus, -1 cap, 0 float), safe state, positioner setpoint θ_ref [rad]
U_I, U_PREF, U_DIST, U_SAFE, U_THREF = 0, 1, 2, 3, 4
NU = 5

# measurements a rig's I/O delivers each control period
M_ALPHA, M_TORQUE, M_PCAP, M_PANN, M_PS, M_PN, M_THETA = 0, 1, 2, 3, 4, 5, 6
NM = 7

# auxiliary outputs of one derivative evaluation
A_TA_R, A_TS_R, A_TA_P, A_TS_P, A_MC, A_PCAP, A_PANN, A_FHYD, A_QD, A_ONSTOP = range(10)
NA = 10

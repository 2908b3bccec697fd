"""Layout of the flat parameter vector shared by the Python and compiled cores.

One float64 array ``p`` carries every parameter of one case, so that the same
scalar functions run as plain Python (for :func:`scipy.integrate.solve_ivp`)
and compiled by numba (for the batched fixed-step integrator).
"""

# vehicle
MS = 0
MU = 1
KS = 2
KT = 3
CT = 4
W = 5  # static tyre load (Ms + Mu) g, N
# damper selection
KIND = 6  # one of KIND_* below
LAW = 7  # one of LAW_* below (target law of the controller)
POLICY = 8  # one of POLICY_*
# law coefficients
C_LIN = 9
C1 = 10
C2 = 11
C3 = 12
C4 = 13
A1 = 14
A2 = 15
AS_FC = 16  # (2.4.24) compression force scale, N
AS_KC = 17  # (2.4.24) compression exponent rate, s/m
AS_BC = 18  # (2.4.24) compression slope factor, s/m
AS_FR = 19  # (2.4.24) rebound force scale, N
AS_KR = 20
AS_BR = 21
SY_F = 22  # (2.4.25) force scale, N
SY_K = 23
SY_B = 24
# generator and circuit
K_MOTOR = 25  # k = B L Lm/Lc, V s/m
RC = 26  # coil resistance, ohm
L_E = 27  # coil inductance, H (0: no inductance state)
E_B = 28
E_D = 29
R_B = 30
CHARGING = 31  # 1.0: switch may go to A-B; 0.0: shunt only
RE_FIXED = 32  # external resistance of the fixed-Re damper, ohm
INV_MS = 33  # 1/Ms, 1/kg (precomputed: the core multiplies instead of dividing)
INV_MU = 34  # 1/Mu, 1/kg
# the harvesting circuit (regen_suspension.parameters: CircuitParams, ConverterParams). The kernel runs
# both on one set of equations: the converter is the bridge's charging branch with no EMF in the loop
# (E_B = E_D = R_B = 0 in the kernel; its battery voltage is the Python side's) and its own switch voltage.
E_SWITCH = 35  # |E_in| above which the switch may go to A-B, V: E_b + E_d (bridge), the minimum input (converter)
CLAMP_V = 36  # clamp across the coil terminals: the voltage it holds, V (inf: no clamp)
KINKS = 37  # what the circuit's evaluation must test for: KINK_MODE + KINK_CLAMP (pack_params sets it)
# the fixed-Re damper's constant loop conductances (pack_params sets them; 0 for the other kinds): its current is
# E_in times one, not E_in over a sum, a division less in each evaluation's chain from Zdot to the force
G_SHUNT = 38  # 1 / (Rc + Re), 1/ohm
G_CHARGING = 39  # 1 / (Rc + Re + r_b), 1/ohm
# and its force's coefficients, F = C Zdot in shunt and C Zdot - F0 sign(Zdot) while charging: k times the current,
# one multiplication from Zdot to the force (N s/m, N)
C_SHUNT = 40  # k^2 / (Rc + Re)
C_CHARGING = 41  # k^2 / (Rc + Re + r_b)
F_CHARGING = 42  # k (E_b + E_d) / (Rc + Re + r_b)
N_PARAMS = 43

# bits of p[KINKS], so that the common case (feasible bridge, no clamp: 0) costs one test per evaluation
KINK_MODE = 1.0  # a mode switch makes the right-hand side jump: the bridge charging with a fixed Re, the
# voltage-switched or as-printed policy, or the inductance (the integrator locates those switches)
KINK_CLAMP = 2.0  # a clamp is fitted (with the inductance only): current_rate tests it

# damper kinds
KIND_LAW = 0  # passive damper that follows its law directly (conventional, linear)
KIND_CONTROLLED = 1  # generator with the ideal Re controller targeting LAW
KIND_FIXED_RE = 2  # generator with constant Re, thesis switching rule

# laws
LAW_LINEAR = 0
LAW_PIECEWISE = 1  # (2.2.1), continuous form
LAW_CONT_ASYM = 2  # (2.4.24)
LAW_CONT_SYM = 3  # (2.4.25)

# switching policies of the controller
POLICY_FEASIBLE = 0
POLICY_VOLTAGE_SWITCHED = 1  # charge whenever |E_in| > E_ch, Re clamped at 0
POLICY_AS_PRINTED = 2  # (2.4.22)/(2.4.23) as printed (dimensionally inconsistent, erratum E6)

# circuit modes (recorded channel "mode")
MODE_PASSIVE = -1  # not an electrical damper
MODE_SHUNT = 0  # switch A-C
MODE_CHARGING = 1  # switch A-B

# a circuit mode held by the integrator up to a located switch (smooth extension); not a parameter
FORCE_NONE = 0
FORCE_SHUNT = 1
FORCE_CHARGING = 2

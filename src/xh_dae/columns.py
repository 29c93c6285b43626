"""Output column names: one string per quantity, with its unit, used for CSV headers and axes.

The same label (``"F_n [N]"``) is the CSV header, the DataFrame column and the plot axis label,
so a file written by ``xh-sim`` can be read back by ``xh-fit`` unchanged.
"""

TIME = "time [s]"
CRANK_ANGLE = "crank angle [deg]"
X3 = "x3 [m]"
V3 = "v3 [m/s]"
A3 = "a3 [m/s^2]"
PHI = "phi [deg]"
P = "p [Pa]"
P_CE = "p_ce [Pa]"
F_H = "F_h [N]"
F_V = "F_v [N]"
F_R23 = "F_r23 [N]"
F_X = "F_x [N]"
F_N = "F_n [N]"
ROD_LENGTH = "L [m]"
Y3 = "y3 [m]"
V_Y3 = "v_y3 [m/s]"
A_Y3 = "a_y3 [m/s^2]"
F_LOWER = "F_lower [N]"
F_UPPER = "F_upper [N]"
F_ROD_TIP = "F_rod_tip [N]"
DRIVE_TORQUE = "drive torque [N m]"
#: cylinder pressures as a pressure card and ``xh-synth --write-pressure`` name them
P_HEAD = "p_head [Pa]"
P_CRANK = "p_crank [Pa]"
#: once-per-revolution pulse as ``xh-synth --keyphasor`` writes it (``xh-fit --keyphasor``)
KEYPHASOR = "keyphasor [V]"


def modal(i: int) -> str:
    """Column of the i-th rod modal coordinate (1-based) [m]."""
    return f"q{i} [m]"


def unit_of(label: str) -> str:
    """The unit inside the brackets of a column label (``"a3 [m/s^2]"`` -> ``"m/s^2"``)."""
    if "[" in label and label.endswith("]"):
        return label[label.rindex("[") + 1:-1]
    return ""


def name_of(label: str) -> str:
    """The quantity name of a column label (``"a3 [m/s^2]"`` -> ``"a3"``)."""
    return label[:label.rindex("[")].strip() if "[" in label else label

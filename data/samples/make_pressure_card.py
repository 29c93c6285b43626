"""Make the synthetic pressure card ``pressure_card_valve_losses.csv`` and its figure.

The card is the default machine's ideal four-phase cycle (``data/params/default.toml``, computed
by xh-dae's own gas law for the dead centres) with what a measured indicator card shows on top:

* valve losses: during suction the cylinder pressure is below the suction line pressure, during
  discharge above the discharge line pressure, by a flow loss proportional to the square of the
  piston speed (``SUCTION_LOSS``, ``DISCHARGE_LOSS`` of the line pressure at the peak speed);
* the under-/over-pressure at valve opening: expansion (compression) goes on past the line
  pressure until the pressure difference opens the valve (``SUCTION_OPENING``,
  ``DISCHARGE_OPENING`` of the line pressure), after which the pressure rings back towards the
  line pressure (a damped oscillation of period ``RING_PERIOD_DEG`` decaying over ``RING_DECAY_DEG``);
* pulsation ripple while a valve is open: a few harmonics of the running speed (``RIPPLE``: order
  -> amplitude as a fraction of the line pressure), faded in and out over ``FADE_DEG``;
* the compression (expansion) polytrope then starts from the pressure actually left in the
  cylinder at the crank-end (head-end) dead centre, so the card is continuous.

Everything here is synthetic (no measurement): it is a realistic-looking input for ``xh-sim
--pressure-card`` and ``xh-synth --pressure-card``, not data of a real machine.

Run from the repository root::

    python data/samples/make_pressure_card.py          # writes the CSV and the PNG beside this file
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from xh_dae import load_parameter_set
from xh_dae.physics.gas import cylinder_pressures
from xh_dae.physics.kinematics import crosshead_kinematics, dead_centres
from xh_dae.physics.pressure_card import write_card

HERE = Path(__file__).resolve().parent
CARD = HERE / "pressure_card_valve_losses.csv"
FIGURE = HERE / "pressure_card_valve_losses.png"

STEP_DEG = 0.1                   # card resolution [deg]
SUCTION_LOSS = 0.04              # flow loss at peak piston speed, fraction of the suction pressure
DISCHARGE_LOSS = 0.05            # flow loss at peak piston speed, fraction of the discharge pressure
SUCTION_OPENING = 0.08           # under-pressure that opens the suction valve, fraction of p_in
DISCHARGE_OPENING = 0.10         # over-pressure that opens the discharge valve, fraction of p_out
RING_PERIOD_DEG = 14.0           # valve ringing after opening [deg]
RING_DECAY_DEG = 7.0             # its decay length [deg]
RIPPLE = {5: 0.02, 9: 0.01, 14: 0.005}  # pulsation: order of the running speed -> fraction of line pressure
FADE_DEG = 8.0                   # fade-in/out of the ripple at valve opening and at the dead centre [deg]


def valve_open_phase(theta, opened, closed, line, loss, opening, ripple_phase):
    """Pressure [Pa] while a valve is open: line ± loss, opening transient, pulsation ripple."""
    rel = np.degrees(theta - opened)
    to_end = np.degrees(closed - theta)
    fade = (1 - np.exp(-rel / FADE_DEG)) * (1 - np.exp(-to_end / FADE_DEG))
    ring = np.exp(-rel / RING_DECAY_DEG) * np.cos(2 * math.pi * rel / RING_PERIOD_DEG)
    ripple = sum(a * np.sin(k * theta + ripple_phase * k) for k, a in RIPPLE.items())
    return line * (1 + loss) + (opening - loss[0]) * line * ring + line * ripple * fade


def make_card(params):
    """Crank angles [deg] in [0, 360), ideal and lossy head-end pressure [Pa] of ``params``."""
    dc = dead_centres(params)
    p_in, p_out, m = params["suction_pressure"], params["discharge_pressure"], params["polytropic_exponent"]
    s0, stroke = params["clearance_length"], dc.stroke
    deg = np.arange(0.0, 360.0, STEP_DEG)
    # one cycle from the head-end dead centre θ_H (slightly below 0) to θ_H + 2π, fine grid
    th = np.linspace(dc.theta_head, dc.theta_head + 2 * math.pi, 72001)
    k = crosshead_kinematics(th, params)
    u = dc.x_head - k.x3
    speed2 = (k.v3 / np.abs(k.v3).max()) ** 2
    p = np.empty_like(th)
    half = th < dc.theta_crank
    # expansion from the discharge-end pressure, then suction
    p_start = p_out  # the discharge phase ends at the head-end dead centre with the line pressure (loss ∝ v² = 0)
    exp_p = p_start * (s0 / (s0 + u)) ** m
    i_open = np.flatnonzero(half & (exp_p <= p_in * (1 - SUCTION_OPENING)))[0]
    p[:i_open] = exp_p[:i_open]
    sl = slice(i_open, int(np.flatnonzero(half)[-1]) + 1)
    p[sl] = valve_open_phase(th[sl], th[i_open], dc.theta_crank, p_in,
                             -SUCTION_LOSS * speed2[sl], -SUCTION_OPENING, 0.3)
    # compression from the pressure left at the crank-end dead centre, then discharge
    j0 = sl.stop
    cmp_p = p[j0 - 1] * ((stroke + s0) / (s0 + u)) ** m
    j_open = j0 + int(np.flatnonzero(cmp_p[j0:] >= p_out * (1 + DISCHARGE_OPENING))[0])
    p[j0:j_open] = cmp_p[j0:j_open]
    sd = slice(j_open, th.size)
    p[sd] = valve_open_phase(th[sd], th[j_open], dc.theta_head + 2 * math.pi, p_out,
                             DISCHARGE_LOSS * speed2[sd], DISCHARGE_OPENING, 1.1)
    lossy = np.interp(np.radians(deg), np.mod(th, 2 * math.pi)[np.argsort(np.mod(th, 2 * math.pi))],
                      p[np.argsort(np.mod(th, 2 * math.pi))], period=2 * math.pi)
    th_card = np.radians(deg)
    ideal, _ = cylinder_pressures(th_card, crosshead_kinematics(th_card, params).x3, params)
    return deg, ideal, lossy


def plot(deg, ideal, lossy, params, path):
    """Pressure over crank angle and the indicator diagram, the ideal cycle beside the card."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    th = np.radians(deg)
    u_mm = (dead_centres(params).x_head - crosshead_kinematics(th, params).x3) * 1e3
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.2), constrained_layout=True)
    ax.plot(deg, ideal / 1e5, "k--", lw=1.0, label="ideal four-phase cycle")
    ax.plot(deg, lossy / 1e5, "C0", lw=1.2, label="synthetic card: valve losses + pulsation")
    ax.axhline(params["suction_pressure"] / 1e5, color="0.6", lw=0.6)
    ax.axhline(params["discharge_pressure"] / 1e5, color="0.6", lw=0.6)
    ax.set_xlabel("crank angle [deg]")
    ax.set_ylabel("head-end pressure [bar]")
    ax.set_xlim(0, 360)
    ax.set_xticks(range(0, 361, 45))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", fontsize=8)
    ax.set_title("Head-end pressure over one revolution")
    bx.plot(u_mm, ideal / 1e5, "k--", lw=1.0, label="ideal")
    bx.plot(u_mm, lossy / 1e5, "C0", lw=1.2, label="synthetic card")
    bx.set_xlabel("piston travel from head-end dead centre u [mm]")
    bx.set_ylabel("head-end pressure [bar]")
    bx.grid(True, alpha=0.3)
    bx.legend(fontsize=8)
    bx.set_title("Indicator (p–u) diagram")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    params = load_parameter_set("default")
    deg, ideal, lossy = make_card(params)
    write_card(CARD, deg, lossy, units="bar",
               comment="SYNTHETIC pressure card (not a measurement): xh-dae default machine, ideal cycle plus\n"
                       "valve losses, opening under-/over-pressure and pulsation ripple; made by\n"
                       "data/samples/make_pressure_card.py. Absolute pressure.")
    plot(deg, ideal, lossy, params, FIGURE)
    print(f"wrote {CARD} ({deg.size} rows, {lossy.min() / 1e5:.3f} to {lossy.max() / 1e5:.3f} bar) and {FIGURE}")


if __name__ == "__main__":
    main()
